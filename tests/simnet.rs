//! The whole fleet under the deterministic network simulator (`sarp_simnet`): the services'
//! own cores, simulated robots and an operator on a virtual clock.
//!
//! - With no faults, every seed decides what the library's run of the same trial decides
//!   (`sarp_eval::run_team_trial`): the same actions from the same waypoints, the same end.
//! - With every kind of fault (delays that reorder keys, duplicates, robots cut off, robots
//!   that die, the policy killed and restarted with its journals, graph fusion killed and
//!   restarted from its state directory, clocks that jump), every seed keeps every invariant
//!   (`sarp_simnet::check::invariant`).
//! - A policy restarted from its journals decides what it would have decided without the
//!   crash; and faults that lose nothing for good (delays that reorder keys, duplicates, the
//!   policy's restarts) change no decision at all.
//!
//! - In a building (four rooms, one and two robots), without faults every seed decides what the
//!   library's building trial decides (`sarp_eval::building::run_building_trial`), and with
//!   every fault keeps every invariant.
//!
//! `SARP_SIMNET_SEEDS` (default 1000 with faults; a fifth of it without, a fiftieth in the
//! building) sets the seeds.

use sarp_agent::Method;
use sarp_simnet::{FaultKinds, SimConfig, SimReport, Summary};

fn seeds() -> u64 {
    std::env::var("SARP_SIMNET_SEEDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1000)
}

/// Seed `seed`'s run: a floor plan and a robot count drawn from it, as `sarp simnet` draws
/// them.
fn config(seed: u64, faults: FaultKinds) -> SimConfig {
    SimConfig::of_seed(seed, faults)
}

fn run(cfg: &SimConfig) -> SimReport {
    let setup = sarp_tests::system_setup();
    sarp_simnet::run(&setup, cfg).unwrap_or_else(|e| panic!("seed {}: {e}", cfg.seed))
}

fn assert_kept(summary: &Summary) {
    let lines: Vec<String> = summary.failures.iter().map(|f| f.to_string()).collect();
    assert!(
        lines.is_empty() && summary.errors.is_empty(),
        "{} invariant failures ({}), errors {:?} (rerun one with `sarp simnet --seed S --faults F --trace`)",
        lines.len(),
        lines.join("; "),
        summary.errors
    );
}

/// Asserts that a simulated run decided what the library's run of the same trial decided:
/// every action from the same waypoint, the same report and cost.
fn assert_decides_as(sim: &SimReport, lib: &sarp_eval::TrialOutcome, what: &str) {
    assert_eq!(
        sim.trajectory(),
        sarp_tests::library_trajectory(lib),
        "{what}"
    );
    let o = sim
        .outcome
        .as_ref()
        .unwrap_or_else(|| panic!("{what}: no end"));
    assert_eq!(
        o.reported_location,
        lib.reported.map(|j| j as u32),
        "{what}"
    );
    assert!(
        (o.total_cost - lib.cost).abs() < 1e-9,
        "{what}: cost {} and {}",
        o.total_cost,
        lib.cost
    );
}

#[test]
fn without_faults_every_seed_decides_as_the_library() {
    let eval = sarp_tests::eval_setup();
    let setup = sarp_tests::system_setup();
    let n = (seeds() / 5).max(1);
    let mut summary = Summary::default();
    for seed in 1..=n {
        let cfg = config(seed, FaultKinds::default());
        let sim = run(&cfg);
        summary.add(&sim);
        let (lib, _) =
            sarp_tests::library_team_run(&eval, &setup, &cfg.scene, cfg.robots, seed, Method::Sarp);
        let what = format!("seed {seed}: {} with {} robots", cfg.scene, cfg.robots);
        assert_decides_as(&sim, &lib, &what);
    }
    assert_kept(&summary);
    assert!(
        summary.faults.is_empty(),
        "faults injected: {:?}",
        summary.faults
    );
    eprintln!("{n} fault-free seeds decided as the library");
}

#[test]
fn with_every_fault_every_seed_keeps_every_invariant() {
    let mut summary = Summary::default();
    for seed in 1..=seeds() {
        summary.add(&run(&config(seed, FaultKinds::all())));
    }
    assert_kept(&summary);
    for kind in [
        "lost",
        "duplicated",
        "robot_died",
        "policy_killed",
        "fusion_killed",
        "clock_jumped",
    ] {
        assert!(
            summary.faults.get(kind).is_some_and(|&n| n > 0),
            "no {kind} fault in {:?}",
            summary.faults
        );
    }
    eprintln!(
        "{} seeds with faults, {} tasks ended ({} reported), faults {:?}",
        summary.seeds, summary.tasks_ended, summary.found, summary.faults
    );
}

/// With faults that lose nothing for good, `sarp_simnet::run` runs each seed again without
/// faults and compares every decision and the end (`check::invariant::SAME_DECISIONS`), when
/// it ends (`NO_STALL`) and the global graph's instances (`SAME_INSTANCES`).
fn decides_as_without_faults(faults: FaultKinds, n: u64) -> Summary {
    assert!(faults.lose_nothing());
    let mut summary = Summary::default();
    for seed in 1..=n {
        summary.add(&run(&config(seed, faults)));
    }
    assert_kept(&summary);
    summary
}

#[test]
fn a_policy_restarted_from_its_journals_decides_as_without_the_crash() {
    let restart = FaultKinds {
        policy_restart: true,
        ..Default::default()
    };
    let summary = decides_as_without_faults(restart, (seeds() / 10).max(1));
    assert!(
        summary.faults.contains_key("policy_killed"),
        "no seed killed the policy"
    );
}

#[test]
fn faults_that_lose_nothing_for_good_change_no_decision() {
    let lossless = FaultKinds {
        delay: true,
        duplicate: true,
        policy_restart: true,
        ..Default::default()
    };
    let summary = decides_as_without_faults(lossless, (seeds() / 5).max(1));
    assert!(
        summary.faults.contains_key("duplicated"),
        "{:?}",
        summary.faults
    );
}

/// Seeds 1851, 1921 and 1961 (all faults): the operator's client cut off while the task ended
/// missed its end; the policy, killed meanwhile, came back with its journal gone and no memory
/// of the end, and started the task again on the operator's repeated assignment. The policy
/// now keeps a record of ended tasks in its state directory (`policy::journal::ENDED`).
#[test]
fn seeds_1851_1921_1961_a_restarted_policy_answers_an_ended_task_with_its_end() {
    for seed in [1851, 1921, 1961] {
        let r = run(&config(seed, FaultKinds::all()));
        assert!(r.failures.is_empty(), "seed {seed}: {:?}", r.failures);
        assert!(r.outcome.is_some(), "seed {seed}: no end");
        for kind in ["policy_killed", "lost"] {
            assert!(
                r.faults.contains_key(kind),
                "seed {seed} no longer holds {kind}: {:?}",
                r.faults
            );
        }
    }
}

/// Seed 17873 (delays and duplicates): the two robots' first local graphs reach graph fusion
/// in the other order than without faults, and the global graph ends with 18 instances instead
/// of 19: fusion associates greedily, image by image. The decisions are the same. The
/// simulator checks instance counts only where fusion took the same images in the same order,
/// and counts the reordered seeds (in 20,000 lossless seeds: 12,813 with another sequence of images, 42 of them with another count).
#[test]
fn seed_17873_images_fused_in_another_order_may_make_other_instances() {
    let lossless = FaultKinds {
        delay: true,
        duplicate: true,
        policy_restart: true,
        ..Default::default()
    };
    let r = run(&config(17873, lossless));
    assert!(r.failures.is_empty(), "{:?}", r.failures);
    let a = r.against_clean.expect("run again without faults");
    assert!(a.fused_reordered && a.instances_differ, "{a:?}");
    let mut clean = run(&config(17873, FaultKinds::default()));
    assert_ne!(r.fused, clean.fused);
    clean.fused.sort();
    let mut fused = r.fused.clone();
    fused.sort();
    assert_eq!(fused, clean.fused, "the same images");
}

/// The building of `tests/building_equivalence.rs`: four rooms.
const BUILDING: (usize, u64) = (4, 7);

#[test]
fn in_a_building_decisions_are_the_library_s_and_faults_keep_every_invariant() {
    use sarp_eval::building::{House, RoomTypeTable};
    let eval = sarp_tests::eval_setup();
    let building = sarp_world::Building::make(&eval.world, BUILDING.0, BUILDING.1).unwrap();
    let name = building.bus_name(&eval.world).unwrap().to_string();
    let house = House::new(&eval.world, building).unwrap();
    let table = RoomTypeTable::from_training(&eval.world);
    let mut summary = Summary::default();
    let n = (seeds() / 50).max(2);
    for seed in 1..=n {
        let robots = 1 + (seed % 2) as usize;
        let clean = SimConfig {
            scene: name.clone(),
            robots,
            ..SimConfig::of_seed(seed, FaultKinds::default())
        };
        let sim = run(&clean);
        let (_, _, lib) = sarp_tests::library_building_run(&eval, &house, &table, robots, seed);
        assert_decides_as(
            &sim,
            &lib,
            &format!("seed {seed}: {name} with {robots} robots"),
        );
        summary.add(&sim);
        summary.add(&run(&SimConfig {
            faults: FaultKinds::all(),
            ..clean
        }));
    }
    assert_kept(&summary);
    eprintln!(
        "{n} building seeds decided as the library, and kept every invariant with faults: {:?}",
        summary.faults
    );
}
