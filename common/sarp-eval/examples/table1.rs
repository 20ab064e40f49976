//! `cargo run --release -p sarp-eval --example table1 -- [--scenes-per-type K]
//! [--trials-per-scene N] [--placements FILE] [--seed S] [--out DIR] [--json] [--data-dir DIR]
//! [--threads N] [--training-trials N] [--max-backups B]`: Table I, like `sarp eval table1`.

mod common;

use sarp_eval::{run_table1, Setup, SetupConfig, Table1Config};

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run() -> Result<(), String> {
    let a = common::Args::parse(&[
        "scenes-per-type",
        "trials-per-scene",
        "placements",
        "seed",
        "out",
        "data-dir",
        "threads",
        "training-trials",
        "max-backups",
    ])?;
    let threads: Option<usize> = match a.flags.get("threads") {
        None => None,
        Some(_) => Some(a.num("threads", 0)?),
    };
    let t0 = std::time::Instant::now();
    let setup = Setup::load(SetupConfig {
        data_dir: a.path("data-dir"),
        placements: a.path("placements"),
        training_trials_per_scene: Some(a.num("training-trials", 20)?),
        solve: sarp_eval::SolveBudget {
            max_backups: a.num("max-backups", sarp_eval::SolveBudget::default().max_backups)?,
            ..sarp_eval::SolveBudget::default()
        },
        ..SetupConfig::default()
    })
    .map_err(|e| e.to_string())?;
    eprintln!(
        "setup: {:.1} s, {} images in D",
        t0.elapsed().as_secs_f64(),
        setup.dataset.image_count()
    );
    let config = Table1Config {
        scenes_per_type: a.num("scenes-per-type", 5)?,
        trials_per_scene: a.num("trials-per-scene", 100)?,
        seed: a.num("seed", 2022)?,
        threads,
        ..Table1Config::default()
    };
    let t1 = std::time::Instant::now();
    let result =
        run_table1(&setup, &config, &common::progress("table1")).map_err(|e| e.to_string())?;
    let secs = t1.elapsed().as_secs_f64();
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&result.to_json()).map_err(|e| e.to_string())?
        );
    } else {
        print!("{}", result.to_text());
        println!(
            "{} floor plans x {} trials, seed {}: {:.1} s ({} solves, {:.1} s solving, summed over threads)",
            result.floor_plans.len(),
            result.trials_per_scene,
            result.seed,
            secs,
            result.solves,
            result.solve_seconds
        );
    }
    if let Some(out) = a.path("out") {
        result.write_all(&out).map_err(|e| e.to_string())?;
        eprintln!("wrote {}", out.display());
    }
    Ok(())
}
