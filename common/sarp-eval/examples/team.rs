//! `cargo run --release -p sarp-eval --example team -- [--trials-per-scene N] [--seed S]
//! [--robots 1,2,4] [--method sarp]`: a team of K robots on the held-out floor plans of Table I
//! (one room each), with and without coordination, on the same trials: mean rounds to the
//! report (time to find), total cost and success, with 95% confidence intervals.
//! The starts of K robots are spread over the waypoints from the trial's start, as
//! `sarp search --robots K` does.

mod common;

use sarp_agent::Coordination;
use sarp_eval::{run_team_trial_with, Method, Setup, SetupConfig};
use sarp_sim::{sample_trial, TrialDraw};

fn main() -> std::process::ExitCode {
    common::exit(run())
}

fn mean_ci(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    (m, 1.96 * (var / n).sqrt())
}

fn run() -> Result<(), String> {
    let a = common::Args::parse(&["trials-per-scene", "seed", "robots", "method", "data-dir"])?;
    let trials: u64 = a.num("trials-per-scene", 25)?;
    let seed: u64 = a.num("seed", 2022)?;
    let method: Method = a
        .flags
        .get("method")
        .map_or(Ok(Method::Sarp), |m| m.parse())?;
    let robots: Vec<usize> = a
        .flags
        .get("robots")
        .map_or("1,2,4", String::as_str)
        .split(',')
        .map(|k| {
            k.parse()
                .map_err(|_| format!("--robots: {k:?} is not a count"))
        })
        .collect::<Result<_, _>>()?;
    let setup = Setup::load(SetupConfig {
        data_dir: a.path("data-dir"),
        ..SetupConfig::default()
    })
    .map_err(|e| e.to_string())?;
    let plans = sarp_world::eval_floor_plans();
    println!(
        "{} on {} held-out floor plans x {trials} trials, seed {seed}",
        method.as_str(),
        plans.len()
    );
    println!(
        "{:>3} {:>12} {:>16} {:>16} {:>8}",
        "K", "coordination", "rounds [95% CI]", "cost [95% CI]", "success"
    );
    for &k in &robots {
        for c in [Coordination::Sequential, Coordination::None] {
            if k == 1 && c == Coordination::None {
                continue;
            }
            let (mut rounds, mut cost, mut found) = (Vec::new(), Vec::new(), 0usize);
            for plan in &plans {
                let n = setup
                    .world
                    .waypoints(plan)
                    .map_err(|e| e.to_string())?
                    .len();
                for i in 0..trials {
                    let spec = sample_trial(&setup.world, plan, TrialDraw::default(), seed, i)
                        .map_err(|e| e.to_string())?;
                    let starts: Vec<usize> = (0..k).map(|r| (spec.start + r * n / k) % n).collect();
                    let o = run_team_trial_with(&setup, &spec, method, &starts, c)
                        .map_err(|e| e.to_string())?;
                    rounds.push(o.rounds() as f64);
                    cost.push(o.cost);
                    found += usize::from(o.success);
                }
            }
            let (r, rc) = mean_ci(&rounds);
            let (m, mc) = mean_ci(&cost);
            println!(
                "{k:>3} {:>12} {:>7.2} ± {:<6.2} {:>7.1} ± {:<6.1} {:>8.3}",
                c.as_str(),
                r,
                rc,
                m,
                mc,
                found as f64 / rounds.len() as f64
            );
        }
    }
    Ok(())
}
