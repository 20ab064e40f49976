//! `sarp search` end to end, embedded: two robots on a kitchen find the target, the recording
//! holds every service's keys, and the global graph has instances both robots saw, once each.
//! Also: shared-belief search with two robots takes fewer rounds on average than one robot.

use sarp_bus::ZenohArgs;
use sarp_mcap::Recording;
use sarp_system::{run_search, SearchConfig};
use sarp_tests::unique_fleet;
use std::sync::Arc;
use std::time::Duration;

fn setup() -> Arc<sarp_system::SystemSetup> {
    sarp_tests::system_setup()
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
        format!("{root}/tasks"),
        format!("{root}/fleet/summary"),
        // A robot's status stays inside its own prefix.
        format!("{root}/robot/*/status"),
    ];
    for s in [
        "perception-relay",
        "graph-fusion",
        "inference",
        "policy",
        "fleet-monitor",
    ] {
        wanted.push(format!("{root}/status/{s}/*"));
    }
    if report.rows.iter().any(|r| r.biased) {
        wanted.push(format!("{root}/inference/request"));
        wanted.push(format!("{root}/inference/reply"));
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
    // Each object is counted once: no two instances seen by both robots are nearest to the
    // same ground-truth object of their label.
    let setup = self::setup();
    let trial = setup
        .world
        .trials("FloorPlan1")
        .nth(report.placement)
        .unwrap();
    let scene = setup.world.scene_of(trial).unwrap();
    // Each real object is counted once: no two instances seen by both robots are nearest to
    // the same ground-truth object of their label. Instances of false positives (the detector
    // hallucinates, and two robots can hallucinate the same label in one place) are not
    // objects: those farther than the fusion tolerance from every object of their label.
    let mut claimed = std::collections::BTreeMap::new();
    let near_truth = |i: &&&sarp_wire::Instance| {
        scene
            .entities
            .iter()
            .any(|e| e.label == i.label && (e.position - i.position).norm() < 0.5)
    };
    let real: Vec<_> = both.iter().filter(near_truth).collect();
    assert!(!real.is_empty(), "no real object was seen by both robots");
    for i in real {
        let nearest = scene
            .entities
            .iter()
            .enumerate()
            .filter(|(_, e)| e.label == i.label)
            .min_by(|(_, a), (_, b)| {
                (a.position - i.position)
                    .norm()
                    .total_cmp(&(b.position - i.position).norm())
            });
        let (e, _) =
            nearest.unwrap_or_else(|| panic!("{} is in no ground-truth object's label", i.label));
        if let Some(other) = claimed.insert(e, i.id) {
            panic!(
                "object {e} ({}) counted twice: instances {other} and {}",
                i.label, i.id
            );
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
    let seeds = [1u64, 2, 3, 4, 5, 6];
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
            eprintln!(
                "robots {robots} seed {seed}: {} rounds, cost {:.1}, found {}, target {}",
                report.steps, report.total_cost, report.found, report.target
            );
            rounds[k] += report.steps;
            if robots == 1 {
                // One robot on the bus is the library's SARP trial with the same seed, run as
                // `sarp search` runs it (its first image counts, unlike Table I's loop).
                let eval = sarp_tests::eval_setup();
                let draw = sarp_sim::TrialDraw::default();
                let spec =
                    sarp_sim::sample_trial(&eval.world, "FloorPlan1", draw, seed, 0).unwrap();
                let lib =
                    sarp_eval::run_team_trial(&eval, &spec, sarp_eval::Method::Sarp, &[spec.start])
                        .unwrap();
                assert_eq!(
                    report.reported_location,
                    lib.reported.map(|j| j as u32),
                    "seed {seed}"
                );
                assert_eq!(report.steps as usize, lib.steps.len(), "seed {seed}");
                assert!(
                    (report.total_cost - lib.cost).abs() < 1e-9,
                    "seed {seed}: {} vs {}",
                    report.total_cost,
                    lib.cost
                );
            }
        }
    }
    assert!(
        rounds[1] < rounds[0],
        "rounds with 1 robot {}, with 2 robots {}",
        rounds[0],
        rounds[1]
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn a_lost_robot_is_announced_and_the_other_finishes() {
    let setup = setup();
    // Seed 7's search goes on for many rounds after the drop, so r2 is always lost before it
    // ends (the stop races r2's answer to its step-2 command; a search that could end at
    // step 3 would sometimes end before r2 is missed).
    let mut cfg = config(2, 7, &unique_fleet("lost"));
    cfg.drop_robot = Some(("r2".into(), 2));
    // A short lease, so the lost robot's liveliness token goes soon even if its session lingers.
    cfg.zenoh.cfg = vec!["transport/link/tx/lease:2000".into()];
    let report = tokio::time::timeout(Duration::from_secs(55), run_search(&cfg, setup, |_| {}))
        .await
        .expect("the search ends in time")
        .expect("the search runs");
    assert_eq!(report.lost, vec!["r2".to_string()], "{report:?}");
    assert_eq!(report.reason, "reported", "{report:?}");
    let last_r2 = report
        .rows
        .iter()
        .filter(|r| r.robot == "r2")
        .map(|r| r.step)
        .max();
    let last_r1 = report
        .rows
        .iter()
        .filter(|r| r.robot == "r1")
        .map(|r| r.step)
        .max();
    assert!(
        last_r1 > last_r2,
        "r1 went on after r2 was lost: r1 {last_r1:?}, r2 {last_r2:?}"
    );
}
