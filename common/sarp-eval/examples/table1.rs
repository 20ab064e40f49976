//! `cargo run --release -p sarp-eval --example table1 -- [--scenes-per-type K]
//! [--trials-per-scene N] [--placements FILE] [--seed S] [--out DIR] [--json] [--data-dir DIR]
//! [--threads N] [--training-trials N] [--max-backups B]`: Table I, like `sarp eval table1`.

mod common;

use sarp_eval::{run_table1, Setup, SetupConfig, Table1Config};

fn main() -> std::process::ExitCode {
    common::exit(run())
}

fn run() -> Result<(), String> {
    let mut known = vec![
        "legacy",
        "methods",
        "floor-plans",
        "scenes-per-type",
        "trials-per-scene",
        "placements",
        "seed",
        "out",
        "data-dir",
        "threads",
        "training-trials",
        "max-backups",
    ];
    known.extend(SetupConfig::OPTIONS);
    let a = common::Args::parse(&known)?;
    let threads: Option<usize> = match a.flags.get("threads") {
        None => None,
        Some(_) => Some(a.num("threads", 0)?),
    };
    let t0 = std::time::Instant::now();
    let base = match a.flags.get("legacy").map(String::as_str) {
        Some("true") => SetupConfig::legacy(),
        None | Some("false") => SetupConfig::default(),
        Some(v) => return Err(format!("--legacy {v}: expected true or false")),
    };
    let mut setup_config = SetupConfig {
        data_dir: a.path("data-dir"),
        placements: a.path("placements"),
        training_trials_per_scene: Some(a.num("training-trials", 20)?),
        solve: sarp_eval::SolveBudget {
            max_backups: a.num("max-backups", sarp_eval::SolveBudget::default().max_backups)?,
            ..sarp_eval::SolveBudget::default()
        },
        ..base
    };
    for name in SetupConfig::OPTIONS {
        if let Some(v) = a.flags.get(name) {
            setup_config.set(name, v).map_err(|e| e.to_string())?;
        }
    }
    let setup = Setup::load(setup_config).map_err(|e| e.to_string())?;
    eprintln!(
        "setup: {:.1} s, {} images behind the counts",
        t0.elapsed().as_secs_f64(),
        sarp_context::CooccurrenceCounts::total_images(&*setup.context_data)
    );
    let config = Table1Config {
        scenes_per_type: a.num("scenes-per-type", 5)?,
        trials_per_scene: a.num("trials-per-scene", 100)?,
        seed: a.num("seed", 2022)?,
        threads,
        // `train`: five training floor plans per room type (for choices that must not be made on
        // the evaluation plans), else a comma-separated list.
        floor_plans: match a.flags.get("floor-plans").map(String::as_str) {
            None => None,
            Some("train") => {
                let train = sarp_world::split::floor_plans_of(
                    setup.world.layouts(),
                    sarp_world::Split::Train,
                );
                let mut out = Vec::new();
                for rt in sarp_world::RoomType::ALL {
                    out.extend(
                        train
                            .iter()
                            .filter(|p| p.room_type == rt)
                            .take(5)
                            .map(|p| p.name.clone()),
                    );
                }
                Some(out)
            }
            Some(list) => Some(list.split(',').map(str::to_owned).collect()),
        },
        methods: match a.flags.get("methods") {
            None => Table1Config::default().methods,
            Some(list) => list
                .split(',')
                .map(|m| m.parse::<sarp_eval::Method>())
                .collect::<Result<Vec<_>, _>>()?,
        },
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
