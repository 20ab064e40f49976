//! `sarp simnet`: the fleet under the deterministic network simulator (`sarp_simnet`), seed
//! after seed, with the faults asked for; a summary of seeds, tasks, faults by kind and
//! invariant failures, and for one seed (`--seed S --trace`) its every delivery and fault.

use anyhow::Context;
use clap::Args;
use sarp_simnet::{FaultKinds, SimConfig, Summary};
use std::path::PathBuf;
use std::time::Instant;

#[derive(Debug, Args)]
pub struct SimnetArgs {
    /// How many seeds to run (1, 2, ... N), unless --seed names one.
    #[arg(long, default_value_t = 100)]
    seeds: u64,
    /// Run this seed only.
    #[arg(long)]
    seed: Option<u64>,
    /// Faults to inject: none, all, or a comma list of delay, duplicate, partition,
    /// robot-death, policy-restart.
    #[arg(long, default_value = "all")]
    faults: FaultKinds,
    /// Robots of the task; without it, one to three drawn from the seed (as `cargo test` runs
    /// them: `SimConfig::of_seed`).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=16))]
    robots: Option<u64>,
    /// The floor plan (a building is given with --building); without either, one of
    /// FloorPlan1, 201, 301, 401 drawn from the seed.
    #[arg(long, conflicts_with = "building")]
    scene: Option<String>,
    /// A building made by `sarp building make`.
    #[arg(long, value_name = "F.json")]
    building: Option<PathBuf>,
    /// Print the run's every delivery and fault (with --seed).
    #[arg(long, requires = "seed")]
    trace: bool,
    /// Stop at the first seed that breaks an invariant (the summary then says how many seeds
    /// it took).
    #[arg(long)]
    fail_fast: bool,
    /// The summary as JSON.
    #[arg(long)]
    json: bool,
    /// Data directory; default `SARP_DATA_DIR` or ../shared/data.
    #[arg(long)]
    data_dir: Option<PathBuf>,
}

pub fn run(a: &SimnetArgs) -> anyhow::Result<()> {
    let setup = sarp_system::load_setup(a.data_dir.clone())?;
    let scene = match &a.building {
        Some(f) => Some(sarp_system::building_scene(&setup.world, f)?),
        None => a.scene.clone(),
    };
    let seeds: Vec<u64> = match a.seed {
        Some(s) => vec![s],
        None => (1..=a.seeds).collect(),
    };
    let t0 = Instant::now();
    let mut summary = Summary::default();
    for &seed in &seeds {
        let mut cfg = SimConfig::of_seed(seed, a.faults);
        cfg.trace = a.trace;
        if let Some(s) = &scene {
            cfg.scene = s.clone();
        }
        if let Some(k) = a.robots {
            cfg.robots = k as usize;
        }
        let report = sarp_simnet::run(&setup, &cfg).with_context(|| format!("seed {seed}"))?;
        for line in &report.trace {
            println!("{line}");
        }
        summary.add(&report);
        if a.fail_fast && !report.failures.is_empty() {
            break;
        }
    }
    print_summary(&summary, t0.elapsed().as_secs_f64(), a.json)?;
    if !summary.failures.is_empty() || !summary.errors.is_empty() {
        anyhow::bail!(
            "{} invariant failure(s), {} error(s); rerun a seed with --seed S --trace",
            summary.failures.len(),
            summary.errors.len()
        );
    }
    Ok(())
}

fn print_summary(s: &Summary, seconds: f64, json: bool) -> anyhow::Result<()> {
    if json {
        let v = serde_json::json!({
            "seeds": s.seeds,
            "tasks_ended": s.tasks_ended,
            "found": s.found,
            "faults": s.faults,
            "failures": s.failures.iter().map(|f| f.to_string()).collect::<Vec<_>>(),
            "errors": s.errors,
            "seconds": seconds,
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    let faults: Vec<String> = s.faults.iter().map(|(k, n)| format!("{k} {n}")).collect();
    println!(
        "simnet: {} seeds, {} tasks ended ({} reported), faults: {}, {} invariant failures, {:.1} s",
        s.seeds,
        s.tasks_ended,
        s.found,
        if faults.is_empty() { "none".into() } else { faults.join(", ") },
        s.failures.len(),
        seconds
    );
    for f in s.failures.iter().take(20) {
        println!("  {f}");
    }
    for e in s.errors.iter().take(20) {
        println!("  error: {e}");
    }
    Ok(())
}
