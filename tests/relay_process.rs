//! The perception relay as its own OS process: another process (this test) publishes
//! hand-written JSON scene graphs over loopback — valid, malformed, with a spoofed robot id, with
//! an unknown label. Valid ones come out as local scene graphs, the others are counted as
//! rejected in the relay's status, the relay keeps running, and it exits 0 on SIGTERM.

use sarp_bus::bus::ZEncoding;
use sarp_bus::{free_port, loopback_endpoint, Bus, ZenohArgs};
use sarp_tests::{bin, unique_fleet, ChildGuard};
use sarp_wire::{LocalSceneGraph, Status};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn graph(robot: &str, seq: u64, label: &str) -> Vec<u8> {
    format!(
        r#"{{"robot_id":"{robot}","seq":{seq},"stamp_ns":1,
        "pose":{{"position":[1.0,1.5,0.0],"orientation_xyzw":[0,0,0,1]}},
        "objects":[{{"label":"{label}","score":0.9,"bbox_xyxy":[0,0,10,10],"centroid_camera":[0.5,-1.0,0.0]}}],
        "relations":[]}}"#
    )
    .into_bytes()
}

#[tokio::test(flavor = "multi_thread")]
async fn relay_process_forwards_valid_json_and_counts_the_rest() {
    let relay_bin = bin("perception-relay", "perception-relay");
    let fleet = unique_fleet("relayproc");
    let endpoint = loopback_endpoint(free_port().unwrap());
    let mut relay = ChildGuard::spawn(
        "perception-relay",
        Command::new(relay_bin)
            .args([
                "--listen",
                &endpoint,
                "--no-multicast-scouting",
                "--fleet",
                &fleet,
            ])
            .arg("--data-dir")
            .arg(sarp_tests::data_dir())
            .stdout(Stdio::null())
            .stderr(Stdio::piped()),
    );
    let bus = Bus::open(
        &ZenohArgs::loopback_peer(&fleet, vec![], vec![endpoint]),
        "robot-r1",
    )
    .await
    .unwrap();
    assert!(
        bus.wait_for_link(Duration::from_secs(20)).await,
        "no link to the relay"
    );
    let keys = bus.keys().clone();
    let out = bus
        .subscribe::<LocalSceneGraph>(&keys.local_graph_any())
        .await
        .unwrap();
    let status = bus
        .subscribe::<Status>(&keys.status("perception-relay", "0"))
        .await
        .unwrap();
    let raw_key = keys.perception_raw("r1");
    bus.wait_for_subscribers(&raw_key, Duration::from_secs(20))
        .await
        .expect("the relay subscribes");

    let inputs: Vec<Vec<u8>> = vec![
        graph("r1", 0, "Apple"),
        b"{\"robot_id\": \"r1\", \"seq\": ".to_vec(), // malformed
        graph("r2", 1, "Apple"),                      // spoofed: r2's graph on r1's key
        graph("r1", 2, "Spaceship"),                  // unknown label
        graph("r1", 3, "Bowl"),                       // still running
    ];
    for bytes in inputs {
        bus.put_raw(&raw_key, bytes, ZEncoding::APPLICATION_JSON)
            .await
            .unwrap();
    }

    let mut forwarded = Vec::new();
    while forwarded.len() < 2 {
        let m = tokio::time::timeout(Duration::from_secs(20), out.recv())
            .await
            .expect("a valid graph comes out of the relay")
            .unwrap()
            .unwrap();
        forwarded.push(m.envelope.body);
    }
    assert_eq!(forwarded[0].detections[0].label, "Apple");
    assert_eq!(forwarded[1].detections[0].label, "Bowl");
    assert!(forwarded.iter().all(|g| g.robot_id == "r1"));

    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        assert!(
            !left.is_zero(),
            "the relay's status never showed 3 rejections"
        );
        let s = tokio::time::timeout(left, status.recv())
            .await
            .unwrap()
            .unwrap()
            .unwrap();
        let s = s.envelope.body;
        if s.rejected >= 3 && s.published >= 2 {
            assert_eq!((s.rejected, s.published), (3, 2));
            break;
        }
    }
    tokio::time::timeout(Duration::from_secs(10), bus.close())
        .await
        .unwrap();
    assert_eq!(
        relay.terminate(Duration::from_secs(20)),
        Some(0),
        "exit 0 on SIGTERM"
    );
}
