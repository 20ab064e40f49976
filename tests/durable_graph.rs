//! Graph fusion with a state directory, as its own OS process: killed with
//! SIGKILL and restarted it comes back at the version it had published, with the same
//! instances, and announces it; `sarp graph show --json` prints that graph. A torn log tail
//! (the process killed in the middle of a write) is cut and reported in the status, and a
//! follower (an inference service that is never restarted) re-syncs by snapshot to the version
//! the restarted fusion announces, also an older one, then follows its new deltas.

use nalgebra::{Isometry3, Point3};
use sarp_bus::service::{ServiceContext, Shutdown};
use sarp_bus::{free_port, loopback_endpoint, Bus, ZenohArgs};
use sarp_context::SceneGraphDataset;
use sarp_tests::{bin, unique_fleet, ChildGuard};
use sarp_wire::{Detection, GraphDelta, GraphSnapshot, LocalSceneGraph, Relation, Status};
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

const LABELS: [&str; 4] = ["Apple", "CounterTop", "Fridge", "Sink"];

/// Robot `robot`'s image `seq`: three objects near its position, two of them new each time.
fn image(robot: &str, seq: u64) -> LocalSceneGraph {
    let x = seq as f64 * 1.3 + if robot == "r1" { 0.0 } else { 40.0 };
    LocalSceneGraph {
        robot_id: robot.into(),
        seq,
        stamp_ns: 0,
        pose: Isometry3::translation(x, 1.5, 0.0),
        detections: (0..3)
            .map(|k| Detection {
                label: LABELS[(seq as usize + k) % LABELS.len()].into(),
                score: 0.9,
                bbox_xyxy: [0.0; 4],
                centroid_camera: Point3::new(0.6 * k as f64, -1.0, 0.2),
            })
            .collect(),
        relations: vec![Relation {
            subject: 0,
            predicate: "near".into(),
            object: 1,
            score: 0.8,
        }],
    }
}

fn dataset() -> SceneGraphDataset {
    let mut d = SceneGraphDataset::new();
    let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
    for i in 0..20 {
        let labels = if i % 2 == 0 {
            s(&["Apple", "CounterTop"])
        } else {
            s(&["Fridge", "Sink"])
        };
        d.push_image(&labels, &[]).unwrap();
    }
    d
}

fn spawn_fusion(fleet: &str, hub: &str, state: &Path, settings: &Path) -> ChildGuard {
    ChildGuard::spawn(
        "graph-fusion",
        Command::new(bin("graph-fusion", "graph-fusion"))
            .args([
                "--connect",
                hub,
                "--no-multicast-scouting",
                "--fleet",
                fleet,
            ])
            .arg("--state-dir")
            .arg(state)
            .arg("--service-config")
            .arg(settings)
            .stdout(Stdio::null())
            .stderr(Stdio::null()),
    )
}

fn sigkill(fusion: &mut ChildGuard) {
    let mut child = fusion.child.take().expect("a running child");
    child.kill().expect("SIGKILL");
    let status = child.wait().expect("wait");
    assert_eq!(status.code(), None, "killed by a signal, not exited");
}

async fn next<T>(what: &str, f: impl std::future::Future<Output = T>) -> T {
    tokio::time::timeout(Duration::from_secs(20), f)
        .await
        .unwrap_or_else(|_| panic!("timed out waiting for {what}"))
}

/// The next delta; `None` after `wait` without one.
async fn delta(sub: &sarp_bus::TypedSubscriber<GraphDelta>, wait: Duration) -> Option<GraphDelta> {
    let m = tokio::time::timeout(wait, sub.recv()).await.ok()?;
    Some(
        m.expect("the subscriber is open")
            .expect("a good delta")
            .envelope
            .body,
    )
}

/// Feeds `images`, returns the deltas they gave (one per image).
async fn feed(
    bus: &Bus,
    deltas: &sarp_bus::TypedSubscriber<GraphDelta>,
    images: impl IntoIterator<Item = LocalSceneGraph>,
) -> Vec<GraphDelta> {
    let mut out = Vec::new();
    for g in images {
        bus.put(&bus.keys().local_graph(&g.robot_id), g.clone())
            .await
            .unwrap();
        let d = next("a delta", delta(deltas, Duration::from_secs(20)))
            .await
            .expect("a delta per image");
        assert_eq!(
            (d.source_robot.as_str(), d.source_seq),
            (g.robot_id.as_str(), g.seq)
        );
        out.push(d);
    }
    out
}

/// The first status of `service` whose extra figures satisfy `ok`.
async fn status_where(
    sub: &sarp_bus::TypedSubscriber<Status>,
    what: &str,
    ok: impl Fn(&Status) -> bool,
) -> Status {
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        assert!(!left.is_zero(), "no status showed {what}");
        let Ok(m) = tokio::time::timeout(left, sub.recv()).await else {
            panic!("no status showed {what}");
        };
        let s = m.unwrap().unwrap().envelope.body;
        if ok(&s) {
            return s;
        }
    }
}

fn extra(s: &Status, name: &str) -> Option<f64> {
    s.extra.iter().find(|(n, _)| n == name).map(|(_, v)| *v)
}

fn graph_show(fleet: &str, hub: &str) -> serde_json::Value {
    let out = Command::new(bin("sarp", "sarp"))
        .args(["graph", "show", "--json", "--connect", hub])
        .args([
            "--no-multicast-scouting",
            "--fleet",
            fleet,
            "--timeout-s",
            "10",
        ])
        .output()
        .expect("sarp runs");
    assert!(
        out.status.success(),
        "sarp graph show failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("one JSON object")
}

fn assert_shows(shown: &serde_json::Value, snapshot: &GraphSnapshot) {
    assert_eq!(shown["version"], snapshot.version);
    assert_eq!(shown["instance_count"], snapshot.instances.len());
    assert_eq!(shown["relation_count"], snapshot.relations.len());
    assert_eq!(
        shown["instances"],
        serde_json::to_value(&snapshot.instances).unwrap()
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn graph_fusion_killed_with_sigkill_comes_back_at_its_version_and_followers_resync() {
    let fleet = unique_fleet("durable");
    let hub_ep = loopback_endpoint(free_port().unwrap());
    let state = tempfile::tempdir().unwrap();
    let settings = state.path().join("fusion.json");
    // Small snapshots, so the restart reads a snapshot and a log.
    std::fs::write(&settings, r#"{"snapshot_every": 7}"#).unwrap();
    let dir = state.path().join("graph");
    let hub = Bus::open(
        &ZenohArgs::loopback_peer(&fleet, vec![hub_ep.clone()], vec![]),
        "test-hub",
    )
    .await
    .unwrap();
    let keys = hub.keys().clone();
    let deltas = hub
        .subscribe::<GraphDelta>(&keys.graph_delta())
        .await
        .unwrap();
    let fusion_status = hub
        .subscribe::<Status>(&keys.status("graph-fusion", "0"))
        .await
        .unwrap();
    let inference_status = hub
        .subscribe::<Status>(&keys.status("inference", "0"))
        .await
        .unwrap();

    // A follower that is never restarted.
    let (trigger, shutdown) = Shutdown::new();
    let inference_bus = Bus::open(
        &ZenohArgs::loopback_peer(&fleet, vec![], vec![hub_ep.clone()]),
        "inference.0",
    )
    .await
    .unwrap();
    let mut inference_ctx = ServiceContext::new(inference_bus, "inference", "0", shutdown);
    inference_ctx.status_period = Duration::from_millis(100);
    let inference = tokio::spawn(inference::run(
        inference_ctx,
        Arc::new(sarp_context::ContextData::Views(dataset())),
        inference::InferenceSettings::default(),
    ));

    let mut fusion = spawn_fusion(&fleet, &hub_ep, &dir, &settings);
    next(
        "graph fusion's token",
        hub.wait_alive(
            &[keys.service_alive("graph-fusion", "0")],
            Duration::from_secs(20),
        ),
    )
    .await
    .expect("graph fusion comes up");
    let announced = next("the announcement", delta(&deltas, Duration::from_secs(20)))
        .await
        .expect("a fresh state directory is announced too");
    assert!(
        announced.is_announcement() && announced.version == 0,
        "{announced:?}"
    );
    hub.wait_alive(
        &[keys.service_alive("inference", "0")],
        Duration::from_secs(20),
    )
    .await
    .expect("inference comes up");

    let images = (0..12).flat_map(|s| [image("r1", s), image("r2", s)]);
    let fed = feed(&hub, &deltas, images).await;
    let before = next("the snapshot", hub.query_snapshot(Duration::from_secs(10)))
        .await
        .unwrap()
        .expect("a snapshot reply");
    assert_eq!(before.body.version, fed.last().unwrap().version);
    assert!(
        before.body.instances.len() > 24,
        "{}",
        before.body.instances.len()
    );
    assert_shows(&graph_show(&fleet, &hub_ep), &before.body);
    let v = before.body.version;
    status_where(&inference_status, "inference at the graph's version", |s| {
        extra(s, "graph_version") == Some(v as f64)
    })
    .await;

    // 1. kill -9, restart: the same graph, announced.
    sigkill(&mut fusion);
    let killed_at = Instant::now();
    let mut fusion = spawn_fusion(&fleet, &hub_ep, &dir, &settings);
    let announced = next("the announcement", delta(&deltas, Duration::from_secs(20)))
        .await
        .expect("the restarted fusion announces its version");
    let restart_s = killed_at.elapsed().as_secs_f64();
    assert!(announced.is_announcement(), "{announced:?}");
    assert_eq!(
        announced.version, v,
        "restored at the version it had published"
    );
    let after = hub
        .query_snapshot(Duration::from_secs(10))
        .await
        .unwrap()
        .expect("a snapshot reply");
    assert_eq!(after.body, before.body, "the same instances and relations");
    assert_shows(&graph_show(&fleet, &hub_ep), &before.body);
    // (Statuses of the killed process may still be queued: wait for the new one's.)
    let s = status_where(&fusion_status, "the restored version", |s| {
        extra(s, "restored_version") == Some(v as f64)
    })
    .await;
    assert_eq!(extra(&s, "log_tail_cut"), Some(0.0));
    // It goes on from there: the next image makes version v + 1, and the follower follows.
    let more = feed(&hub, &deltas, [image("r1", 100)]).await;
    assert_eq!((more[0].base_version, more[0].version), (v, v + 1));
    status_where(
        &inference_status,
        "inference following the restarted fusion",
        |s| extra(s, "graph_version") == Some((v + 1) as f64),
    )
    .await;

    // 2. kill -9 in the middle of a write (a torn last frame): the tail is cut and reported,
    // the graph comes back one version older, and the follower, ahead now, re-syncs down.
    sigkill(&mut fusion);
    let log = dir.join(sarp_store::LOG_FILE);
    let bytes = std::fs::read(&log).unwrap();
    assert!(
        bytes.len() > 24 + 8,
        "delta v + 1 is in the log, not only in a snapshot"
    );
    let torn = bytes.len() - 3;
    std::fs::write(&log, &bytes[..torn]).unwrap();
    let mut fusion = spawn_fusion(&fleet, &hub_ep, &dir, &settings);
    let announced = next("the announcement", delta(&deltas, Duration::from_secs(20)))
        .await
        .expect("announced");
    assert_eq!(announced.version, v, "the torn delta v + 1 is not loaded");
    let s = status_where(&fusion_status, "the cut", |s| {
        extra(s, "log_tail_cut") == Some(1.0)
    })
    .await;
    assert_eq!(extra(&s, "restored_version"), Some(v as f64));
    assert_eq!(
        extra(&s, "log_tail_cut_bytes"),
        Some((torn - std::fs::metadata(&log).unwrap().len() as usize) as f64),
        "the status says how much was cut"
    );
    let s = status_where(
        &inference_status,
        "inference back at the announced version",
        |s| extra(s, "graph_version") == Some(v as f64),
    )
    .await;
    // The first restart was at the follower's version: nothing to do then.
    assert_eq!(extra(&s, "leader_restarts"), Some(1.0), "{s:?}");
    // And follows the new deltas without a restart of its own.
    let more = feed(&hub, &deltas, [image("r2", 100), image("r2", 101)]).await;
    assert_eq!(more[1].version, v + 2);
    status_where(&inference_status, "inference following again", |s| {
        extra(s, "graph_version") == Some((v + 2) as f64)
    })
    .await;
    assert_eq!(
        fusion.terminate(Duration::from_secs(20)),
        Some(0),
        "exit 0 on SIGTERM"
    );
    trigger.trigger();
    next("inference", inference)
        .await
        .unwrap()
        .expect("inference ran without an error");
    hub.close().await;
    eprintln!("restart after SIGKILL to the announcement: {restart_s:.2} s");
}
