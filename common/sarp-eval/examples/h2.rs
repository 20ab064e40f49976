//! `cargo run --release -p sarp-eval --example h2 -- [--max-extra-objects K] [--trials N]
//! [--seed S] [--out DIR] [--json] [--data-dir DIR] [--floor-plan NAME]`: H-2, like
//! `sarp eval h2` (plus [--training-trials N] [--max-backups B]).

mod common;

use sarp_eval::{run_h2, H2Config, Setup, SetupConfig};

fn main() -> std::process::ExitCode {
    common::exit(run())
}

fn run() -> Result<(), String> {
    let a = common::Args::parse(&[
        "max-extra-objects",
        "trials",
        "seed",
        "out",
        "data-dir",
        "floor-plan",
        "training-trials",
        "max-backups",
    ])?;
    let setup = Setup::load(SetupConfig {
        data_dir: a.path("data-dir"),
        training_trials_per_scene: Some(a.num("training-trials", 20)?),
        solve: sarp_eval::SolveBudget {
            max_backups: a.num("max-backups", sarp_eval::SolveBudget::default().max_backups)?,
            ..sarp_eval::SolveBudget::default()
        },
        ..SetupConfig::default()
    })
    .map_err(|e| e.to_string())?;
    let config = H2Config {
        floor_plan: a.flags.get("floor-plan").cloned(),
        max_extra_objects: a.num("max-extra-objects", 3)?,
        trials: a.num("trials", 100)?,
        seed: a.num("seed", 2022)?,
    };
    let t0 = std::time::Instant::now();
    let result = run_h2(&setup, &config, &common::progress("h2")).map_err(|e| e.to_string())?;
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&result).map_err(|e| e.to_string())?
        );
    } else {
        print!("{}", result.to_text());
        println!("{:.1} s", t0.elapsed().as_secs_f64());
    }
    if let Some(out) = a.path("out") {
        result.write_all(&out).map_err(|e| e.to_string())?;
        eprintln!("wrote {}", out.display());
    }
    Ok(())
}
