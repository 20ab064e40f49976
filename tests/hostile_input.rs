//! Hostile input on graph fusion's key (`graph/local/<id>`, issue 16 item 4): random bytes,
//! truncated, trailing and oversized bincode, another schema version, a million detections,
//! two thousand detections, a NaN pose, another robot's graph on a robot's key. Each is
//! rejected with a counted reason in the status (`rejected.<reason>`), nothing of them reaches
//! the graph, and fusion goes on fusing valid images.

use nalgebra::{Isometry3, Point3};
use sarp_bus::bus::ZEncoding;
use sarp_bus::service::{ServiceContext, Shutdown};
use sarp_bus::{free_port, loopback_endpoint, Bus, ZenohArgs};
use sarp_tests::unique_fleet;
use sarp_wire::codec::encode;
use sarp_wire::{Detection, Envelope, GraphDelta, LocalSceneGraph, Status};
use std::time::{Duration, Instant};

fn image(robot: &str, seq: u64, detections: usize) -> LocalSceneGraph {
    LocalSceneGraph {
        robot_id: robot.into(),
        seq,
        stamp_ns: 0,
        pose: Isometry3::translation(1.0, 1.5, 0.0),
        detections: (0..detections)
            .map(|k| Detection {
                label: "Apple".into(),
                score: 0.9,
                bbox_xyxy: [0.0; 4],
                centroid_camera: Point3::new(0.7 * k as f64, -1.0, 0.2),
            })
            .collect(),
        relations: vec![],
    }
}

fn extra(s: &Status, name: &str) -> f64 {
    s.extra
        .iter()
        .find(|(n, _)| n == name)
        .map_or(0.0, |(_, v)| *v)
}

#[tokio::test(flavor = "multi_thread")]
async fn graph_fusion_rejects_each_hostile_input_with_a_counted_reason() {
    let fleet = unique_fleet("hostile");
    let ep = loopback_endpoint(free_port().unwrap());
    let client = Bus::open(
        &ZenohArgs::loopback_peer(&fleet, vec![ep.clone()], vec![]),
        "relay.0",
    )
    .await
    .unwrap();
    let keys = client.keys().clone();
    let (trigger, shutdown) = Shutdown::new();
    let mut ctx = ServiceContext::new(
        Bus::open(
            &ZenohArgs::loopback_peer(&fleet, vec![], vec![ep.clone()]),
            "graph-fusion.0",
        )
        .await
        .unwrap(),
        "graph-fusion",
        "0",
        shutdown,
    );
    ctx.status_period = Duration::from_millis(100);
    let fusion = tokio::spawn(graph_fusion::run(
        ctx,
        graph_fusion::FusionSettings::default(),
    ));
    let deltas = client
        .subscribe::<GraphDelta>(&keys.graph_delta())
        .await
        .unwrap();
    let status = client
        .subscribe::<Status>(&keys.status("graph-fusion", "0"))
        .await
        .unwrap();
    client
        .wait_alive(
            &[keys.service_alive("graph-fusion", "0")],
            Duration::from_secs(20),
        )
        .await
        .expect("fusion comes up");
    let key = keys.local_graph("r1");
    let bin = ZEncoding::APPLICATION_OCTET_STREAM;
    let valid = encode(&Envelope::new("relay.0", 100, 0, image("r1", 0, 2)));
    let mut other_version = Envelope::new("relay.0", 101, 0, image("r1", 1, 2));
    other_version.schema_version = 99;
    let mut nan = image("r1", 2, 2);
    nan.pose.translation.vector.x = f64::NAN;
    let mut far = image("r1", 3, 2);
    far.detections[1].centroid_camera.z = 1e300;
    let mut trailing = valid.clone();
    trailing.extend([0, 1, 2]);
    let hostile: Vec<(&str, Vec<u8>)> = vec![
        ("undecodable", vec![0xFF; 37]),
        ("undecodable", valid[..valid.len() / 2].to_vec()),
        ("trailing_bytes", trailing),
        ("schema_version", encode(&other_version)),
        ("too_large", vec![0; 17 * 1024 * 1024]),
        (
            "too_large",
            encode(&Envelope::new("relay.0", 102, 0, image("r1", 4, 1_000_000))),
        ),
        (
            "invalid_content",
            encode(&Envelope::new("relay.0", 103, 0, image("r1", 5, 2000))),
        ),
        (
            "invalid_content",
            encode(&Envelope::new("relay.0", 104, 0, nan)),
        ),
        (
            "invalid_content",
            encode(&Envelope::new("relay.0", 105, 0, far)),
        ),
        (
            "robot_mismatch",
            encode(&Envelope::new("relay.0", 106, 0, image("r9", 6, 2))),
        ),
    ];
    for (_, bytes) in &hostile {
        tokio::time::timeout(
            Duration::from_secs(20),
            client.put_raw(&key, bytes.clone(), bin.clone()),
        )
        .await
        .unwrap()
        .unwrap();
    }
    // Then a valid image: fusion is still running, and it is the first thing in the graph.
    client.put(&key, image("r1", 7, 2)).await.unwrap();
    let d = tokio::time::timeout(Duration::from_secs(20), deltas.recv())
        .await
        .expect("the valid image is fused")
        .unwrap()
        .unwrap()
        .envelope
        .body;
    assert_eq!((d.source_seq, d.base_version, d.version), (7, 0, 1));
    assert_eq!(
        d.instances.len(),
        2,
        "nothing of the hostile inputs is in the graph"
    );
    let deadline = Instant::now() + Duration::from_secs(20);
    let s = loop {
        let left = deadline.saturating_duration_since(Instant::now());
        assert!(!left.is_zero(), "no status showed every rejection");
        let s = tokio::time::timeout(left, status.recv())
            .await
            .expect("a status")
            .unwrap()
            .unwrap()
            .envelope
            .body;
        if extra(&s, "graph_version") >= 1.0 {
            break s;
        }
    };
    assert_eq!(s.rejected, hostile.len() as u64, "{s:?}");
    for reason in [
        "undecodable",
        "trailing_bytes",
        "schema_version",
        "too_large",
        "invalid_content",
        "robot_mismatch",
    ] {
        let want = hostile.iter().filter(|(r, _)| *r == reason).count() as f64;
        assert_eq!(
            extra(&s, &format!("rejected.{reason}")),
            want,
            "rejected.{reason}: {s:?}"
        );
    }
    assert_eq!(extra(&s, "instances"), 2.0);
    trigger.trigger();
    let graph = tokio::time::timeout(Duration::from_secs(10), fusion)
        .await
        .unwrap()
        .unwrap()
        .expect("fusion stops cleanly");
    assert_eq!(graph.len(), 2);
    client.close().await;
}
