//! The perception relay over loopback: hand-written JSON scene graphs from another session
//! (valid, malformed, spoofed robot id, unknown label). Valid ones reach the global graph, the
//! others are counted as rejected in the relay's Status, and the relay keeps running.

use sarp_bus::service::{ServiceContext, Shutdown};
use sarp_bus::{free_port, loopback_endpoint, Bus, ZenohArgs};
use sarp_tests::unique_fleet;
use sarp_wire::perception::LabelSet;
use sarp_wire::Status;
use std::time::Duration;
use zenoh::bytes::Encoding;

fn graph_json(robot: &str, seq: u64, label: &str, x: f64) -> String {
    format!(
        r#"{{"robot_id":"{robot}","seq":{seq},"stamp_ns":1,
        "pose":{{"position":[{x},1.5,0.0],"orientation_xyzw":[0,0,0,1]}},
        "objects":[{{"label":"{label}","score":0.9,"bbox_xyxy":[0,0,10,10],"centroid_camera":[0.5,-1.0,0.0]}}],
        "relations":[]}}"#
    )
}

async fn open(fleet: &str, listen: Vec<String>, connect: Vec<String>, name: &str) -> Bus {
    Bus::open(&ZenohArgs::loopback_peer(fleet, listen, connect), name)
        .await
        .unwrap()
}

#[tokio::test(flavor = "multi_thread")]
async fn relay_forwards_valid_and_counts_bad_input() {
    let fleet = unique_fleet("relay");
    let ep = loopback_endpoint(free_port().unwrap());
    let (trigger, shutdown) = Shutdown::new();
    let mut relay_ctx = ServiceContext::new(
        open(&fleet, vec![ep.clone()], vec![], "relay").await,
        "perception-relay",
        "0",
        shutdown.clone(),
    );
    relay_ctx.status_period = Duration::from_millis(100);
    let fusion_ctx = ServiceContext::new(
        open(&fleet, vec![], vec![ep.clone()], "fusion").await,
        "graph-fusion",
        "0",
        shutdown.clone(),
    );
    let labels = LabelSet::new(["Apple", "Bowl"]);
    let relay = tokio::spawn(perception_relay::run(relay_ctx, labels));
    let fusion = tokio::spawn(graph_fusion::run(
        fusion_ctx,
        graph_fusion::FusionSettings::default(),
    ));
    let robot = open(&fleet, vec![], vec![ep.clone()], "python-node").await;
    assert!(robot.wait_for_link(Duration::from_secs(10)).await);
    let keys = robot.keys().clone();
    let status = robot
        .subscribe::<Status>(&keys.status("perception-relay", "0"))
        .await
        .unwrap();
    // Wait until the relay is up (its status arrives).
    tokio::time::timeout(Duration::from_secs(10), status.recv())
        .await
        .expect("relay status")
        .unwrap()
        .unwrap();
    // And fusion: its token follows its subscriptions and its snapshot queryable.
    robot
        .wait_alive(
            &[
                keys.service_alive("perception-relay", "0"),
                keys.service_alive("graph-fusion", "0"),
            ],
            Duration::from_secs(10),
        )
        .await
        .expect("the relay and fusion come up");

    let put = |key: String, body: String| {
        let robot = &robot;
        async move {
            robot
                .put_raw(&key, body.into_bytes(), Encoding::APPLICATION_JSON)
                .await
                .unwrap()
        }
    };
    put(keys.perception_raw("r1"), graph_json("r1", 0, "Apple", 0.0)).await;
    put(
        keys.perception_raw("r1"),
        "{\"robot_id\": \"r1\", \"seq\": ".into(),
    )
    .await;
    put(keys.perception_raw("r1"), graph_json("r2", 1, "Apple", 5.0)).await;
    put(
        keys.perception_raw("r1"),
        graph_json("r1", 2, "Spaceship", 5.0),
    )
    .await;
    put(keys.perception_raw("r3"), graph_json("r3", 0, "Bowl", 9.0)).await;

    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    let last = loop {
        let s = tokio::time::timeout(Duration::from_secs(5), status.recv())
            .await
            .expect("status")
            .unwrap()
            .unwrap();
        let s = s.envelope.body;
        if (s.received, s.rejected, s.published) == (5, 3, 2) {
            break s;
        }
        assert!(
            tokio::time::Instant::now() < deadline,
            "relay status never reached 5/3/2: {s:?}"
        );
    };
    assert_eq!(last.service, "perception-relay");
    assert!(!relay.is_finished(), "the relay stopped on bad input");

    // The relay has published both graphs; fusion may not have fused the second yet.
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    let labels = loop {
        let snap = tokio::time::timeout(
            Duration::from_secs(5),
            robot.query_snapshot(Duration::from_secs(3)),
        )
        .await
        .unwrap()
        .unwrap();
        let mut labels: Vec<(String, Vec<String>)> = snap
            .iter()
            .flat_map(|s| &s.body.instances)
            .map(|i| (i.label.clone(), i.seen_by.clone()))
            .collect();
        labels.sort();
        if labels.len() >= 2 || tokio::time::Instant::now() >= deadline {
            break labels;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    assert_eq!(
        labels,
        vec![
            ("Apple".into(), vec!["r1".into()]),
            ("Bowl".into(), vec!["r3".into()])
        ]
    );

    trigger.trigger();
    tokio::time::timeout(Duration::from_secs(5), relay)
        .await
        .unwrap()
        .unwrap()
        .unwrap();
    tokio::time::timeout(Duration::from_secs(5), fusion)
        .await
        .unwrap()
        .unwrap()
        .unwrap();
    robot.close().await;
}
