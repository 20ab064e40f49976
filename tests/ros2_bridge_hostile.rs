//! Hostile input on every ROS 2 key `ros2-bridge` reads, from an independent peer (raw
//! `eclipse-zenoh` + rosbags, `tests/scripts/ros2_hostile.py`): samples without rmw_zenoh's
//! attachment or with a short one, truncated CDR, a Detection3D declaring 10^6 hypotheses, a
//! payload shorter than the CDR header, a NaN pose, an unnormalised pose, a pose in an unknown
//! frame. Each is counted under its reason; the bridge stays up and takes the good pose that
//! follows (the robot's sarp token appears).

use sarp_bus::service::{ServiceContext, Shutdown};
use sarp_bus::Bus;
use sarp_tests::{python_with, repo_root, skip_outside_ci, unique_fleet};
use std::sync::Arc;
use std::time::Duration;

#[tokio::test(flavor = "multi_thread")]
async fn every_bad_sample_is_counted_and_the_bridge_stays_up() {
    let Some(py) = python_with(&["zenoh", "rosbags"]) else {
        skip_outside_ci("no Python with eclipse-zenoh and rosbags");
        return;
    };
    let sarp_tests::LoopbackRouter {
        router,
        endpoint,
        client,
    } = sarp_tests::loopback_router(&unique_fleet("ros2-hostile")).await;
    let setup = sarp_tests::system_setup();
    let world = Arc::new(ros2_bridge::BridgeWorld::of(setup.world.clone()));
    let bus = Bus::open(&client, "ros2-bridge.r1")
        .await
        .expect("a session");
    let (stop, shutdown) = Shutdown::new();
    let ctx = ServiceContext::for_robot(bus, "ros2-bridge", "r1", shutdown);
    let counters = ctx.counters.clone();
    let bridge = tokio::spawn(async move {
        let robot = ros2_bridge::RobotBinding {
            id: "r1".into(),
            namespace: "/r1".into(),
        };
        ros2_bridge::run(ctx, &world, "FloorPlan1", robot, Default::default()).await
    });
    // Its status comes on the robot's status key, as a sarp robot's.
    let statuses = router
        .subscribe::<sarp_wire::Status>(&router.keys().robot_status("r1"))
        .await
        .expect("a status subscription");
    // The bridge's subscriptions are up once its tokens are.
    let tokens = router
        .subscribe_liveliness("@ros2_lv/0/**", true)
        .await
        .expect("liveliness");
    tokio::time::timeout(Duration::from_secs(20), async {
        loop {
            let c = tokens.recv().await.expect("liveliness");
            if c.alive && c.key.contains("/MS/") && c.key.contains("%r1%detections") {
                break;
            }
        }
    })
    .await
    .expect("the bridge subscribes");

    let peer = std::process::Command::new(py)
        .arg(repo_root().join("tests/scripts/ros2_hostile.py"))
        .args(["--connect", &endpoint])
        .output()
        .expect("python runs");
    assert!(
        peer.status.success(),
        "the peer failed: {}",
        String::from_utf8_lossy(&peer.stderr)
    );
    // The good pose made the robot alive: the bridge took it after all the bad ones.
    let alive = router.keys().robot_alive("r1");
    router
        .wait_alive(&[alive], Duration::from_secs(20))
        .await
        .expect("the bridge is up and took the good pose");
    let status = counters.status("ros2-bridge", "r1", 0.0);
    let count = |name: &str| sarp_tests::hostile::extra(&status, name);
    assert_eq!(count("ros2_no_attachment"), 1.0, "{status:?}");
    assert_eq!(count("ros2_bad_attachment"), 1.0, "{status:?}");
    assert_eq!(count("ros2_bad_cdr"), 3.0, "{status:?}");
    assert_eq!(count("rejected.ros2_bad_pose"), 2.0, "{status:?}");
    assert_eq!(count("rejected.ros2_unknown_frame"), 1.0, "{status:?}");
    // The counts reach the fleet in the bridge's periodic status.
    tokio::time::timeout(Duration::from_secs(20), async {
        loop {
            let Ok(s) = statuses.recv().await.expect("statuses") else {
                continue;
            };
            let s = s.envelope.body;
            if sarp_tests::hostile::extra(&s, "ros2_bad_cdr") == 3.0 {
                break;
            }
        }
    })
    .await
    .expect("a status with the refusals counted");
    assert!(
        !bridge.is_finished(),
        "the bridge stopped: {:?}",
        bridge.await
    );
    stop.trigger();
    let ended = tokio::time::timeout(Duration::from_secs(20), bridge)
        .await
        .expect("the bridge stops in time")
        .expect("no panic");
    assert!(ended.is_ok(), "{ended:?}");
}
