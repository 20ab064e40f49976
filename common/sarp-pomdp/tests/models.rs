//! Real benchmark models: parsing, round trip, and solver bounds against SARSOP's figures
//! (README table in the data dir).
mod common;

use sarp_pomdp::cassandra;
use sarp_pomdp::simulate::simulate;
use sarp_pomdp::solver::{Budget, SolveOptions, Solver};

/// (file, |S|, SARSOP LB, SARSOP UB)
const MODELS: [(&str, usize, f64, f64); 9] = [
    ("Tiger.pomdp", 2, 19.3711, 19.3721),
    ("tiger-grid.pomdp", 36, 2.25115, 2.53283),
    ("Hallway.pomdp", 60, 0.991656, 1.20726),
    ("Hallway2.pomdp", 92, 0.351237, 0.907369),
    ("TagAvoid.pomdp", 870, -6.23906, -1.78008),
    ("RockSample_4_4.pomdp", 257, 17.9245, 17.9245),
    ("RockSample_5_5.pomdp", 801, 19.2369, 20.5702),
    ("RockSample_5_7.pomdp", 3201, 24.4754, 27.0900),
    ("RockSample_7_8.pomdp.gz", 12545, 20.3879, 25.3244),
];

fn backups(n: u64) -> SolveOptions {
    SolveOptions {
        max_backups: Some(n),
        ..SolveOptions::default()
    }
}

#[test]
fn every_shipped_model_parses_with_its_size() {
    for (name, ns, _, _) in MODELS {
        let m = common::load(name);
        assert_eq!(m.num_states(), ns, "{name}");
        assert!((m.initial_belief().sum() - 1.0).abs() < 1e-9, "{name}");
    }
}

#[test]
fn written_models_parse_back_to_the_same_model() {
    for (name, _, _, _) in &MODELS[..7] {
        let m = common::load(name);
        let text = cassandra::to_string(&m);
        let back = cassandra::parse(&text).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(back == m, "{name}: round trip differs");
    }
}

#[test]
fn tiger_lower_bound_matches_sarsop() {
    let m = common::load("Tiger.pomdp");
    let mut s = Solver::new(&m, backups(20_000)).unwrap();
    let r = s.run(Budget::default());
    assert!(r.converged, "{r:?}");
    assert!((r.lower_bound - 19.3711).abs() <= 19.3711 * 5e-4, "{r:?}");
    assert!(r.lower_bound <= r.upper_bound + 1e-9);
    // The policy's value at b0 is its lower bound.
    let p = s.policy();
    assert!((p.value(m.initial_belief()).unwrap() - r.lower_bound).abs() < 1e-9);
}

fn tiger_with_start(start_line: &str) -> sarp_pomdp::Pomdp {
    let text = std::fs::read_to_string(common::model_path("Tiger.pomdp")).unwrap();
    let text = text.replace(
        "observations: obs-left obs-right",
        &format!("observations: obs-left obs-right\n{start_line}"),
    );
    cassandra::parse(&text).unwrap()
}

#[test]
fn tiger_variants_from_the_readme() {
    for (line, lb, ub) in [
        ("start: tiger-right", 28.4027, 28.4036),
        ("start: 0.9 0.1", 22.5735, 22.5744),
    ] {
        let m = tiger_with_start(line);
        let (_, r) = sarp_pomdp::solve(&m, &backups(20_000)).unwrap();
        assert!(r.converged, "{line}: {r:?}");
        assert!((r.lower_bound - lb).abs() <= lb * 5e-4, "{line}: {r:?}");
        assert!(
            r.upper_bound >= lb - 1e-6 && r.lower_bound <= ub + 1e-6,
            "{line}: {r:?}"
        );
    }
}

#[test]
fn rocksample_4x4_converges_to_sarsop_value() {
    let m = common::load("RockSample_4_4.pomdp");
    let (_, r) = sarp_pomdp::solve(&m, &backups(30_000)).unwrap();
    assert!((r.lower_bound - 17.9245).abs() <= 17.9245 * 5e-3, "{r:?}");
    assert!(r.lower_bound <= r.upper_bound + 1e-9, "{r:?}");
}

/// Solves `name` with a fixed deterministic backup budget and checks the bounds against
/// SARSOP's 60/120 s figures (README table): LB <= our UB, LB at least the blind-policy bound,
/// SARSOP's LB <= our UB, our LB <= SARSOP's UB, and our LB no more than 0.5% below SARSOP's.
fn check_against_sarsop(name: &str, budget: u64) {
    let (_, _, sarsop_lb, sarsop_ub) = MODELS
        .into_iter()
        .find(|m| m.0 == name)
        .expect("a shipped model");
    let m = common::load(name);
    let mut s = Solver::new(&m, backups(budget)).unwrap();
    let blind = s.report().lower_bound;
    let r = s.run(Budget::default());
    eprintln!("{name}: blind {blind:.5} -> {r:?}");
    assert!(r.lower_bound <= r.upper_bound + 1e-9, "{name}: {r:?}");
    assert!(r.lower_bound >= blind - 1e-9, "{name}: {r:?}");
    assert!(
        r.upper_bound >= sarsop_lb - 1e-3 * sarsop_lb.abs().max(1.0),
        "{name}: UB below SARSOP's LB: {r:?}"
    );
    assert!(
        r.lower_bound <= sarsop_ub + 1e-3 * sarsop_ub.abs().max(1.0),
        "{name}: LB above SARSOP's UB: {r:?}"
    );
    let tol = 5e-3 * sarsop_lb.abs();
    assert!(
        r.lower_bound >= sarsop_lb - tol,
        "{name}: LB {} more than 0.5% below SARSOP's {sarsop_lb}",
        r.lower_bound
    );
    // The policy's value at b0 is the reported lower bound.
    let v = s.policy().value(m.initial_belief()).unwrap();
    assert!(
        (v - r.lower_bound).abs() < 1e-9,
        "{name}: policy value {v} vs {r:?}"
    );
}

/// Every shipped model but the three mazes (one test each below, they take longer).
#[test]
fn bounds_after_a_fixed_budget_are_consistent_with_sarsop() {
    for (name, n) in [
        ("Tiger.pomdp", 5_000),
        ("TagAvoid.pomdp", 4_000),
        ("RockSample_4_4.pomdp", 30_000),
        ("RockSample_5_5.pomdp", 5_000),
        ("RockSample_5_7.pomdp", 2_000),
        ("RockSample_7_8.pomdp.gz", 2_000),
    ] {
        check_against_sarsop(name, n);
    }
}

#[test]
fn tiger_grid_reaches_sarsop_lower_bound_within_a_fixed_budget() {
    check_against_sarsop("tiger-grid.pomdp", 20_000);
}

#[test]
fn hallway_reaches_sarsop_lower_bound_within_a_fixed_budget() {
    check_against_sarsop("Hallway.pomdp", 34_000);
}

#[test]
fn hallway2_reaches_sarsop_lower_bound_within_a_fixed_budget() {
    check_against_sarsop("Hallway2.pomdp", 20_000);
}

#[test]
fn backup_budget_makes_the_solver_deterministic() {
    let m = common::load("tiger-grid.pomdp");
    let (p1, r1) = sarp_pomdp::solve(&m, &backups(300)).unwrap();
    let (p2, r2) = sarp_pomdp::solve(&m, &backups(300)).unwrap();
    assert_eq!(p1, p2);
    assert_eq!(r1.lower_bound, r2.lower_bound);
    assert_eq!(r1.upper_bound, r2.upper_bound);
}

/// The check (1000 runs of 100 steps) and a sharper one. A run's discounted return
/// has a standard deviation of about 30 on Tiger (one wrong door costs 110), so 1000 runs only
/// pin the mean to +-1.9; 100 steps also cut off `gamma^100 V ~ 0.11` of the value. With 20000
/// runs of 300 steps (cut-off below 1e-5) the mean must match the bound to +-0.45.
#[test]
fn tiger_policy_simulates_to_its_lower_bound() {
    let m = common::load("Tiger.pomdp");
    let (p, r) = sarp_pomdp::solve(&m, &backups(20_000)).unwrap();
    for (runs, steps) in [(1000, 100), (20_000, 300)] {
        let sim = simulate(&m, &p, runs, steps, 7).unwrap();
        eprintln!("{sim:?} vs LB {}", r.lower_bound);
        assert!(
            (sim.mean - r.lower_bound).abs() <= sim.ci95,
            "{sim:?} vs {}",
            r.lower_bound
        );
    }
}

#[test]
fn policies_round_trip_through_json_and_sarsop_xml() {
    let m = common::load("Tiger.pomdp");
    let (p, _) = sarp_pomdp::solve(&m, &backups(5_000)).unwrap();
    let back = sarp_pomdp::AlphaPolicy::from_json(&p.to_json()).unwrap();
    assert_eq!(back, p);
    let mut xml = Vec::new();
    p.write_sarsop_xml("Tiger.pomdp", &mut xml).unwrap();
    let xml = String::from_utf8(xml).unwrap();
    assert!(xml.contains("<AlphaVector vectorLength=\"2\" numObsValue=\"1\""));
    let back = sarp_pomdp::AlphaPolicy::from_sarsop_xml(&xml, m.action_names().to_vec()).unwrap();
    assert_eq!(back.vectors(), p.vectors());
    // A tampered version is refused.
    let bad = p.to_json().replace("\"version\":1", "\"version\":99");
    assert!(sarp_pomdp::AlphaPolicy::from_json(&bad).is_err());
}
