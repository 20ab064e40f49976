//! Trials per second of each method (policies solved beforehand, so this measures the agents'
//! loop: perception, fusion, BP, belief updates, policy look-ups), with the predefined tour as
//! the in-run reference; then the wall time of a Table I run, cold cache (solves included).
//!
//! `cargo bench -p sarp-eval --bench trials`. The Table I part runs the full default size
//! (5 floor plans per room type x 100 trials); `SARP_BENCH_TRIALS_PER_SCENE=N` runs a fraction
//! and extrapolates linearly in the number of trials (labelled as such).

use sarp_eval::{run_table1, run_trial, Method, Setup, SetupConfig, Table1Config};
use std::time::Instant;

/// `SARP_DATA_DIR`, else the repo's `../shared/data` (cargo runs benches in the crate dir).
fn config() -> SetupConfig {
    let dir = match std::env::var_os("SARP_DATA_DIR").filter(|v| !v.is_empty()) {
        Some(d) => std::path::PathBuf::from(d),
        None => std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data"),
    };
    SetupConfig {
        data_dir: Some(dir),
        ..SetupConfig::default()
    }
}

fn main() {
    let t0 = Instant::now();
    let setup = Setup::load(config()).expect("data directory (SARP_DATA_DIR)");
    println!(
        "setup (world, rates, D): {:.2} s",
        t0.elapsed().as_secs_f64()
    );

    let plans = ["FloorPlan3", "FloorPlan212", "FloorPlan301", "FloorPlan401"];
    let specs: Vec<_> = plans
        .iter()
        .flat_map(|p| (0..25).map(move |i| (p, i)))
        .map(|(p, i)| {
            sarp_sim::sample_trial(&setup.world, p, sarp_sim::TrialDraw::default(), 99, i)
                .expect("trial")
        })
        .collect();
    // Warm the policy cache so that the timing below is the agents alone.
    let t1 = Instant::now();
    for s in &specs {
        run_trial(&setup, s, Method::Uniform).expect("trial");
    }
    println!(
        "warm-up ({} solves): {:.2} s",
        setup.solve_stats().solves,
        t1.elapsed().as_secs_f64()
    );
    let mut rates = Vec::new();
    for m in Method::ALL {
        let t = Instant::now();
        let mut steps = 0;
        for s in &specs {
            steps += run_trial(&setup, s, m).expect("trial").steps.len();
        }
        let secs = t.elapsed().as_secs_f64();
        rates.push((m, specs.len() as f64 / secs, steps as f64 / secs));
    }
    let reference = rates
        .iter()
        .find(|r| r.0 == Method::Predefined)
        .map_or(1.0, |r| r.1);
    println!("single thread, {} trials per method:", specs.len());
    for (m, tps, sps) in &rates {
        println!(
            "  {:<16} {:>9.1} trials/s {:>10.0} actions/s   ratio to predefined {:.3}",
            m.as_str(),
            tps,
            sps,
            tps / reference
        );
    }

    let full = 100;
    let n: usize = std::env::var("SARP_BENCH_TRIALS_PER_SCENE")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(full);
    let fresh = Setup::load(config()).expect("data directory");
    let t2 = Instant::now();
    let r = run_table1(
        &fresh,
        &Table1Config {
            trials_per_scene: n,
            ..Table1Config::default()
        },
        &|_, _| {},
    )
    .expect("table 1");
    let secs = t2.elapsed().as_secs_f64();
    let threads = rayon::current_num_threads();
    if n == full {
        println!(
            "Table I, full default size ({} floor plans x {n} trials x {} methods), {threads} threads: {secs:.1} s; \
             {} solves took {:.1} s summed over threads ({:.0}% of thread time)",
            r.floor_plans.len(),
            r.methods.len(),
            r.solves,
            r.solve_seconds,
            100.0 * r.solve_seconds / (secs * threads as f64)
        );
    } else {
        println!(
            "Table I FRACTION: {} floor plans x {n} of {full} trials, {threads} threads: {secs:.1} s; \
             EXTRAPOLATED to the full size: about {:.0} s (solves, {:.1} s, do not scale with trials, so this overestimates)",
            r.floor_plans.len(),
            secs * full as f64 / n as f64,
            r.solve_seconds
        );
    }
}
