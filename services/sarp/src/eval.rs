//! `sarp eval table1` and `sarp eval h2`: the paper's Table I and H-2 experiments on the
//! held-out AI2-THOR floor plans. All logic is in `sarp_eval`; this module parses arguments,
//! shows progress and prints.

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use sarp_eval::{run_h2, run_table1, H2Config, Setup, SetupConfig, Table1Config};
use std::path::PathBuf;

/// Arguments of `sarp eval`.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    #[command(subcommand)]
    pub command: EvalCommand,
}

/// Subcommands of `sarp eval`.
#[derive(Debug, clap::Subcommand)]
pub enum EvalCommand {
    /// Table I: cost and success of SARP and the baselines per room type.
    Table1(Table1Args),
    /// H-2: cost, success and solve time against the number of extra objects.
    H2(H2Args),
}

/// Arguments of `sarp eval table1`.
#[derive(Debug, clap::Args)]
pub struct Table1Args {
    /// Held-out floor plans per room type (at most 5).
    #[arg(long, default_value_t = 5)]
    pub scenes_per_type: usize,
    /// Trials per floor plan.
    #[arg(long, default_value_t = 100)]
    pub trials_per_scene: usize,
    /// Another trial-placements file (ALFRED's JSON-lines schema).
    #[arg(long)]
    pub placements: Option<PathBuf>,
    #[arg(long, default_value_t = 2022)]
    pub seed: u64,
    /// Directory for table1.{txt,csv,json,svg} and table1_trials.jsonl.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the JSON summary instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Data directory (else SARP_DATA_DIR, else ../shared/data).
    #[arg(long)]
    pub data_dir: Option<PathBuf>,
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
}

/// Arguments of `sarp eval h2`.
#[derive(Debug, clap::Args)]
pub struct H2Args {
    /// Largest number k of extra (non-target) objects.
    #[arg(long, default_value_t = 3)]
    pub max_extra_objects: usize,
    /// Trials per k.
    #[arg(long, default_value_t = 100)]
    pub trials: usize,
    #[arg(long, default_value_t = 2022)]
    pub seed: u64,
    /// Directory for h2.{txt,csv,json,svg}.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Data directory (else SARP_DATA_DIR, else ../shared/data).
    #[arg(long)]
    pub data_dir: Option<PathBuf>,
}

pub fn run(args: &EvalArgs) -> Result<()> {
    match &args.command {
        EvalCommand::Table1(a) => table1(a),
        EvalCommand::H2(a) => h2(a),
    }
}

fn bar() -> ProgressBar {
    let pb = ProgressBar::new(0);
    pb.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} trials, {elapsed} (eta {eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    pb
}

fn load(data_dir: &Option<PathBuf>, placements: Option<PathBuf>) -> Result<Setup> {
    eprintln!("loading the world and measuring the detector on the training floor plans...");
    Setup::load(SetupConfig {
        data_dir: data_dir.clone(),
        placements,
        ..SetupConfig::default()
    })
    .context("loading the evaluation setup")
}

fn table1(a: &Table1Args) -> Result<()> {
    let setup = load(&a.data_dir, a.placements.clone())?;
    let config = Table1Config {
        scenes_per_type: a.scenes_per_type,
        trials_per_scene: a.trials_per_scene,
        seed: a.seed,
        threads: a.threads,
        ..Table1Config::default()
    };
    let pb = bar();
    let result = run_table1(&setup, &config, &|done, total| {
        pb.set_length(total as u64);
        pb.set_position(done as u64);
    })
    .context("running Table I")?;
    pb.finish_and_clear();
    if a.json {
        println!("{}", serde_json::to_string_pretty(&result.to_json())?);
    } else {
        print!("{}", result.to_text());
        println!(
            "{} floor plans x {} trials, seed {}; {} offline solves ({:.1} s)",
            result.floor_plans.len(),
            result.trials_per_scene,
            result.seed,
            result.solves,
            result.solve_seconds
        );
    }
    if let Some(out) = &a.out {
        result
            .write_all(out)
            .with_context(|| format!("writing results to {}", out.display()))?;
        eprintln!("wrote {}", out.display());
    }
    Ok(())
}

fn h2(a: &H2Args) -> Result<()> {
    let setup = load(&a.data_dir, None)?;
    let config = H2Config {
        max_extra_objects: a.max_extra_objects,
        trials: a.trials,
        seed: a.seed,
        ..H2Config::default()
    };
    let pb = bar();
    let result = run_h2(&setup, &config, &|done, total| {
        pb.set_length(total as u64);
        pb.set_position(done as u64);
    })
    .context("running H-2")?;
    pb.finish_and_clear();
    if a.json {
        println!("{}", serde_json::to_string_pretty(&result)?);
    } else {
        print!("{}", result.to_text());
    }
    if let Some(out) = &a.out {
        result
            .write_all(out)
            .with_context(|| format!("writing results to {}", out.display()))?;
        eprintln!("wrote {}", out.display());
    }
    Ok(())
}
