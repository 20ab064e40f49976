//! sarp's ROS 2 node against a ROS 2 robot played by an independent peer (raw `eclipse-zenoh`
//! and `rosbags`, `tests/scripts/ros2_peer.py`) on one router: the peer's liveliness query
//! lists sarp's node and entity tokens exactly as `sarp_ros2` writes them (types, RIHS01
//! hashes, QoS); it receives the goal on its `goal_pose` data key with a valid 33-byte
//! attachment (sequence 1, the publisher's GID) and decodes it to the pose sent; of the four
//! poses it answers with, sarp refuses the three bad ones (no attachment, a short attachment,
//! truncated CDR), each naming the key, and takes the good one with the peer's attachment.

use sarp_bus::ros2::{Ros2Node, Ros2Refusal};
use sarp_bus::{free_port, loopback_endpoint, Bus, Mode, ZenohArgs};
use sarp_ros2::keys::{self, Entity, EntityKind, Qos};
use sarp_ros2::msg::builtin_interfaces::Time;
use sarp_ros2::msg::geometry_msgs::*;
use sarp_ros2::msg::std_msgs::Header;
use sarp_tests::{python_with, repo_root, skip_outside_ci, unique_fleet};
use std::time::Duration;

const WAIT: Duration = Duration::from_secs(20);

#[tokio::test(flavor = "multi_thread")]
async fn a_ros2_peer_sees_sarps_node_takes_its_goal_and_its_bad_poses_are_refused() {
    let Some(py) = python_with(&["zenoh", "rosbags"]) else {
        skip_outside_ci("no Python with eclipse-zenoh and rosbags");
        return;
    };
    let endpoint = loopback_endpoint(free_port().expect("a free port"));
    let bus = Bus::open(
        &ZenohArgs {
            mode: Some(Mode::Router),
            listen: vec![endpoint.clone()],
            no_multicast_scouting: true,
            fleet: unique_fleet("ros2-peer"),
            ..Default::default()
        },
        "ros2-test",
    )
    .await
    .expect("the router opens");
    let node = Ros2Node::declare(&bus, 0, "/robot1", "sarp_bridge")
        .await
        .expect("the node");
    let goals = node
        .publisher::<PoseStamped>("goal_pose", Qos::DEFAULT)
        .await
        .expect("the goal publisher");
    let poses = node
        .subscription::<PoseWithCovarianceStamped>("amcl_pose", Qos::DEFAULT)
        .await
        .expect("the pose subscription");
    let peer_tokens = bus
        .subscribe_liveliness("@ros2_lv/0/**", true)
        .await
        .expect("a liveliness subscriber");

    let child = std::process::Command::new(py)
        .arg(repo_root().join("tests/scripts/ros2_peer.py"))
        .args(["--connect", &endpoint, "--ns", "/robot1"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("python starts");
    let peer_done = tokio::task::spawn_blocking(move || child.wait_with_output());
    // The peer's subscription is up once its token is.
    tokio::time::timeout(WAIT, async {
        loop {
            let c = peer_tokens.recv().await.expect("liveliness");
            if c.alive && c.key.contains("/MS/") && c.key.contains("%robot1%goal_pose") {
                break;
            }
        }
    })
    .await
    .expect("the peer subscribes to goal_pose");
    let goal = PoseStamped {
        header: Header {
            stamp: Time {
                sec: 1_700_000_000,
                nanosec: 5,
            },
            frame_id: "map".into(),
        },
        pose: Pose {
            position: Point {
                x: 1.5,
                y: -2.25,
                z: 0.0,
            },
            orientation: Quaternion {
                x: 0.0,
                y: 0.0,
                z: 0.6,
                w: 0.8,
            },
        },
    };
    goals.put(&goal).await.expect("the goal goes out");

    let mut refused = Vec::new();
    let got = tokio::time::timeout(WAIT, async {
        loop {
            match poses.recv().await.expect("the subscription") {
                Ok(ok) => break ok,
                Err(why) => refused.push(why),
            }
        }
    })
    .await;
    let out = tokio::time::timeout(WAIT * 3, peer_done)
        .await
        .expect("the peer ends")
        .expect("the waiting thread")
        .expect("its output");
    assert!(
        out.status.success(),
        "the peer failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (pose, attachment) = got.expect("a good pose comes");
    assert_eq!(pose.pose.pose, goal.pose);
    assert_eq!(attachment.sequence, 1);
    assert_eq!(attachment.gid, core::array::from_fn(|i| i as u8));
    assert_eq!(refused.len(), 3, "{refused:?}");
    assert!(matches!(refused[0], Ros2Refusal::NoAttachment { .. }));
    assert!(matches!(refused[1], Ros2Refusal::Attachment { .. }));
    assert!(matches!(refused[2], Ros2Refusal::Cdr { .. }));
    for r in &refused {
        assert!(r.to_string().contains(poses.key()), "{r}");
    }

    let peer: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    // The goal as the peer decoded it, and the attachment as zenoh.ext read it.
    assert_eq!(peer["goal"]["frame_id"], "map");
    assert_eq!(peer["goal"]["sec"], 1_700_000_000);
    assert_eq!(peer["goal"]["x"], 1.5);
    assert_eq!(peer["goal"]["y"], -2.25);
    assert_eq!(peer["goal"]["qw"], 0.8);
    assert_eq!(peer["attachment"]["len"], 33);
    assert_eq!(peer["attachment"]["seq"], 1);
    // The tokens it listed: the node's and each entity's, exactly.
    let listed: Vec<String> = peer["tokens"]
        .as_array()
        .expect("tokens")
        .iter()
        .map(|t| t.as_str().unwrap().to_owned())
        .collect();
    let n = node.node();
    assert!(listed.contains(&n.token()), "{listed:?}");
    let entities: Vec<Entity> = listed
        .iter()
        .filter(|t| !t.contains("/NN/"))
        .map(|t| Entity::parse(t).expect("an entity token"))
        .collect();
    let find = |kind: EntityKind, topic: &str| {
        entities
            .iter()
            .find(|e| e.kind == kind && e.topic == topic)
            .unwrap_or_else(|| panic!("no {kind:?} on {topic} in {listed:?}"))
    };
    let pub_ = find(EntityKind::Publisher, "/robot1/goal_pose");
    assert_eq!(pub_.type_name, "geometry_msgs::msg::dds_::PoseStamped_");
    assert_eq!(pub_.type_hash, POSE_STAMPED.rihs01());
    assert_eq!(pub_.qos, "1:2:1,10:,:,:,,");
    assert_eq!(pub_.node, *n);
    assert_eq!(
        peer["attachment"]["gid"],
        keys::gid(&pub_.token())
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect::<String>()
    );
    let sub = find(EntityKind::Subscription, "/robot1/amcl_pose");
    assert_eq!(
        sub.type_name,
        "geometry_msgs::msg::dds_::PoseWithCovarianceStamped_"
    );
    assert_eq!(sub.type_hash, POSE_WITH_COVARIANCE_STAMPED.rihs01());
}

/// A latched topic (transient local, as `/sarp/scene_graph`): three samples published before
/// an independent transient-local subscriber (raw `eclipse-zenoh`'s AdvancedSubscriber with
/// history, what rmw_zenoh's transient-local subscription is) joins; on joining it gets the
/// last one, with its attachment, and the publisher's token says transient local, depth 1.
#[tokio::test(flavor = "multi_thread")]
async fn a_late_transient_local_subscriber_gets_the_last_latched_sample() {
    let Some(py) = python_with(&["zenoh", "rosbags"]) else {
        skip_outside_ci("no Python with eclipse-zenoh and rosbags");
        return;
    };
    let net = sarp_tests::loopback_router(&unique_fleet("ros2-latched")).await;
    let bus = Bus::open(&net.client.with_timestamping(), "ros2-latched")
        .await
        .expect("a session");
    let node = Ros2Node::declare(&bus, 0, "/", "sarp_views")
        .await
        .expect("the node");
    let latched = node
        .publisher::<sarp_ros2::msg::std_msgs::String>("/sarp/test", Qos::LATCHED)
        .await
        .expect("a latched publisher");
    for data in ["first", "second", "third"] {
        latched
            .put(&sarp_ros2::msg::std_msgs::String { data: data.into() })
            .await
            .expect("a put");
    }
    let out = std::process::Command::new(py)
        .arg(repo_root().join("tests/scripts/ros2_latched.py"))
        .args(["--connect", &net.endpoint, "--topic", "/sarp/test"])
        .output()
        .expect("python runs");
    assert!(
        out.status.success(),
        "the peer failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    assert_eq!(
        report["received"],
        serde_json::json!([{ "data": "third", "seq": 3 }]),
        "{report}"
    );
    let tokens = report["tokens"].as_array().expect("tokens");
    assert_eq!(tokens.len(), 1, "{report}");
    assert!(
        tokens[0].as_str().unwrap().ends_with("/1:1:1,1:,:,:,,"),
        "{report}"
    );
    // A volatile publisher keeps nothing for a late subscriber: the same peer gets nothing.
    let volatile = node
        .publisher::<sarp_ros2::msg::std_msgs::String>("/sarp/volatile", Qos::DEFAULT)
        .await
        .expect("a publisher");
    volatile
        .put(&sarp_ros2::msg::std_msgs::String {
            data: "gone".into(),
        })
        .await
        .expect("a put");
    let out = std::process::Command::new(python_with(&["zenoh"]).unwrap())
        .arg(repo_root().join("tests/scripts/ros2_latched.py"))
        .args([
            "--connect",
            &net.endpoint,
            "--topic",
            "/sarp/volatile",
            "--wait-s",
            "2",
        ])
        .output()
        .expect("python runs");
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    assert_eq!(report["received"], serde_json::json!([]), "{report}");
    drop((latched, volatile, node));
    bus.close().await;
    net.router.close().await;
}
