//! `sarp simnet`: the fleet under the deterministic network simulator (`sarp_simnet`), seed
//! after seed, with the faults asked for; a summary of seeds, tasks, faults by kind and
//! invariant failures, and for one seed (`--seed S --trace`) its every delivery and fault.

use anyhow::Context;
use clap::Args;
use sarp_simnet::{FaultKinds, SimConfig, SimError, SimReport, Summary};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc;
use std::time::Instant;

#[derive(Debug, Args)]
pub struct SimnetArgs {
    /// How many seeds to run (--first, --first + 1, ...), unless --seed names one.
    #[arg(long, default_value_t = 100)]
    seeds: u64,
    /// The first of the seeds to run, so that a long run can be split between machines or
    /// resumed.
    #[arg(long, default_value_t = 1)]
    first: u64,
    /// Threads that run seeds side by side. A seed's run is the same on whichever thread it
    /// runs, and the summary and traces come in seed order.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=256))]
    jobs: u64,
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
    let setup = sarp_system::load_setup(a.data_dir.clone(), None)?;
    let scene = match &a.building {
        Some(f) => Some(sarp_system::building_scene(&setup.world, f)?),
        None => a.scene.clone(),
    };
    let seeds: Vec<u64> = match a.seed {
        Some(s) => vec![s],
        None => {
            let last = a.first.checked_add(a.seeds).with_context(|| {
                format!(
                    "--first {} with --seeds {} passes u64::MAX",
                    a.first, a.seeds
                )
            })?;
            (a.first..last).collect()
        }
    };
    let configs: Vec<SimConfig> = seeds
        .iter()
        .map(|&seed| {
            let mut cfg = SimConfig::of_seed(seed, a.faults);
            cfg.trace = a.trace;
            if let Some(s) = &scene {
                cfg.scene = s.clone();
            }
            if let Some(k) = a.robots {
                cfg.robots = k as usize;
            }
            cfg
        })
        .collect();
    let t0 = Instant::now();
    let mut summary = Summary::default();
    let mut error = None;
    run_in_order(&setup, &configs, a.jobs as usize, |seed, result| {
        let report = match result {
            Ok(r) => r,
            Err(e) => {
                error = Some(anyhow::Error::new(e).context(format!("seed {seed}")));
                return Flow::Stop;
            }
        };
        for line in &report.trace {
            println!("{line}");
        }
        summary.add(&report);
        if a.fail_fast && !report.failures.is_empty() {
            Flow::Stop
        } else {
            Flow::Go
        }
    });
    if let Some(e) = error {
        return Err(e);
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

/// Whether a run of seeds goes on after a seed's report.
enum Flow {
    Go,
    Stop,
}

/// Runs every config on `jobs` threads and hands each report to `take` in seed order, until it
/// says stop (the seeds still running then finish, and their reports are dropped).
fn run_in_order(
    setup: &sarp_system::SystemSetup,
    configs: &[SimConfig],
    jobs: usize,
    mut take: impl FnMut(u64, Result<SimReport, SimError>) -> Flow,
) {
    let next = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let (tx, rx) = mpsc::channel();
    std::thread::scope(|scope| {
        for _ in 0..jobs.min(configs.len()) {
            let tx = tx.clone();
            let (next, stop) = (&next, &stop);
            scope.spawn(move || loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                if i >= configs.len() || stop.load(Ordering::Relaxed) {
                    break;
                }
                if tx.send((i, sarp_simnet::run(setup, &configs[i]))).is_err() {
                    break;
                }
            });
        }
        drop(tx);
        let mut waiting = BTreeMap::new();
        let mut due = 0;
        for (i, result) in rx {
            waiting.insert(i, result);
            while let Some(result) = waiting.remove(&due) {
                if let Flow::Stop = take(configs[due].seed, result) {
                    stop.store(true, Ordering::Relaxed);
                    return;
                }
                due += 1;
            }
        }
    });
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
            "fused_reordered": s.fused_reordered,
            "reordered_instances_differ": s.reordered_instances_differ,
            "fused_twice": s.fused_twice,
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
    if s.fused_reordered > 0 {
        println!(
            "  graph fusion took another sequence of the same images than without faults on {} seeds ({} with an image fused twice); {} of them ended with another count of instances",
            s.fused_reordered, s.fused_twice, s.reordered_instances_differ
        );
    }
    for f in s.failures.iter().take(20) {
        println!("  {f}");
    }
    for e in s.errors.iter().take(20) {
        println!("  error: {e}");
    }
    Ok(())
}
