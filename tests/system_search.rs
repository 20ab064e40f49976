//! `sarp search` end to end, embedded: two robots on a kitchen find the target, the recording
//! holds every service's keys, and the global graph has instances both robots saw, once each.
//! Also: shared-belief search with two robots takes fewer rounds on average than one robot.

use sarp_bus::ZenohArgs;
use sarp_mcap::Recording;
use sarp_system::{run_search, SearchConfig};
use sarp_tests::unique_fleet;
use std::sync::{Arc, OnceLock};
use std::time::Duration;

fn setup() -> Arc<sarp_eval::Setup> {
    static SETUP: OnceLock<Arc<sarp_eval::Setup>> = OnceLock::new();
    SETUP
        .get_or_init(|| Arc::new(sarp_system::load_setup(None).expect("the data directory loads")))
        .clone()
}

fn config(robots: usize, seed: u64, fleet: &str) -> SearchConfig {
    SearchConfig {
        scene: "FloorPlan1".into(),
        target: None,
        robots,
        seed,
        zenoh: ZenohArgs {
            fleet: fleet.into(),
            ..Default::default()
        },
        timeout: Duration::from_secs(50),
        ..Default::default()
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn two_robots_find_the_target_and_everything_is_recorded() {
    let setup = setup();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("search.mcap");
    let fleet = unique_fleet("search");
    let mut cfg = config(2, 1, &fleet);
    cfg.record = Some(out.clone());
    let report = tokio::time::timeout(Duration::from_secs(55), run_search(&cfg, setup, |_| {}))
        .await
        .expect("the search ends in time")
        .expect("the search runs");
    assert!(report.found, "not found: {report:?}");
    assert!(report.steps > 0 && report.total_cost > 0.0, "{report:?}");
    assert!(
        report.rows.iter().any(|r| r.robot == "r1") && report.rows.iter().any(|r| r.robot == "r2")
    );

    let rec = Recording::open(&out).unwrap();
    assert!(rec.info.has_summary);
    assert_eq!(rec.info.messages, report.messages_recorded);
    let root = format!("sarp/{fleet}");
    let mut wanted = vec![
        format!("{root}/robot/*/perception/raw"),
        format!("{root}/robot/*/observation"),
        format!("{root}/robot/*/command"),
        format!("{root}/graph/local/*"),
        format!("{root}/graph/delta"),
        format!("{root}/task/*"),
        format!("{root}/fleet/summary"),
    ];
    for s in [
        "perception-relay",
        "graph-fusion",
        "inference",
        "policy",
        "fleet-monitor",
        "sim-robot",
    ] {
        wanted.push(format!("{root}/status/{s}/*"));
    }
    if report.rows.iter().any(|r| r.biased) {
        wanted.push(format!("{root}/inference/request/*"));
        wanted.push(format!("{root}/inference/reply/*"));
    }
    for w in &wanted {
        assert!(rec.matching(w).count() > 0, "nothing recorded on {w}");
    }

    let graph = report.graph.expect("fusion answered the snapshot query");
    let both: Vec<_> = graph
        .instances
        .iter()
        .filter(|i| i.seen_by.len() >= 2)
        .collect();
    assert!(!both.is_empty(), "no instance was seen by both robots");
    for (a_i, a) in graph.instances.iter().enumerate() {
        for b in &graph.instances[a_i + 1..] {
            if a.label == b.label {
                let d = (a.position.x - b.position.x).hypot(a.position.z - b.position.z);
                assert!(
                    d > sarp_fusion::FusionConfig::default().match_radius_m,
                    "{} counted twice: {a:?} {b:?}",
                    a.label
                );
            }
        }
    }
    // Nothing was lost or rejected on the way.
    let relay = &report.statuses["perception-relay"];
    assert_eq!(relay.rejected, 0);
    assert!(relay.published > 0);
}

#[tokio::test(flavor = "multi_thread")]
async fn two_robots_sharing_a_belief_need_fewer_rounds_than_one() {
    let setup = setup();
    let seeds = [1u64, 2, 3];
    let mut rounds = [0u32; 2];
    for (k, robots) in [1usize, 2].into_iter().enumerate() {
        for &seed in &seeds {
            let cfg = config(robots, seed, &unique_fleet("rounds"));
            let report = tokio::time::timeout(
                Duration::from_secs(50),
                run_search(&cfg, setup.clone(), |_| {}),
            )
            .await
            .expect("the search ends in time")
            .expect("the search runs");
            rounds[k] += report.steps;
        }
    }
    assert!(
        rounds[1] < rounds[0],
        "rounds with 1 robot {}, with 2 robots {}",
        rounds[0],
        rounds[1]
    );
}
