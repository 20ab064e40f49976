//! `sarp solve MODEL.pomdp`: solve a POMDP with the point-based solver, like SARSOP's pomdpsol.

use anyhow::{bail, Context, Result};
use sarp_pomdp::solver::{SolveOptions, Solver};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Output format of the policy file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PolicyFormat {
    /// Our JSON format (versioned).
    Json,
    /// SARSOP's `.policy` XML.
    Sarsop,
}

/// Arguments of `sarp solve`.
#[derive(Debug, clap::Args)]
pub struct SolveArgs {
    /// Model file (.pomdp or .pomdp.gz). A path that does not exist is also looked up in
    /// <data-dir>/pomdp/.
    pub model: PathBuf,
    /// Stop when the gap between the bounds at the initial belief is at most this.
    #[arg(long, default_value_t = 1e-3)]
    pub precision: f64,
    /// Time limit in seconds.
    #[arg(long)]
    pub timeout: Option<f64>,
    /// Limit on point-based backups (a deterministic budget).
    #[arg(long)]
    pub max_backups: Option<u64>,
    /// Write the policy here (JSON, or SARSOP XML when the name ends in `.policy`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Force the policy format instead of choosing by extension.
    #[arg(long, value_enum)]
    pub format: Option<PolicyFormat>,
    /// Print one JSON object {"lower_bound","upper_bound","time_s","alpha_vectors","converged"}.
    #[arg(long)]
    pub json: bool,
    /// Data directory (for bare model names).
    #[arg(long, env = "SARP_DATA_DIR", default_value = "../shared/data")]
    pub data_dir: PathBuf,
}

fn resolve_model(args: &SolveArgs) -> PathBuf {
    if args.model.exists() {
        return args.model.clone();
    }
    let alt = args.data_dir.join("pomdp").join(&args.model);
    if alt.exists() {
        alt
    } else {
        args.model.clone()
    }
}

/// Runs `sarp solve`.
pub fn run(args: &SolveArgs) -> Result<()> {
    let path = resolve_model(args);
    let t0 = Instant::now();
    let model = sarp_pomdp::cassandra::load(&path)
        .with_context(|| format!("loading {}", path.display()))?;
    let load_s = t0.elapsed().as_secs_f64();
    let time_limit = match args.timeout {
        Some(t) if t.is_finite() && t > 0.0 => Some(Duration::from_secs_f64(t)),
        Some(t) => bail!("--timeout {t}: must be a positive number of seconds"),
        None => None,
    };
    let opts = SolveOptions {
        precision: args.precision,
        time_limit,
        max_backups: args.max_backups,
        ..Default::default()
    };
    let mut solver = Solver::new(&model, opts).context("starting the solver")?;
    let report = solver.run(Default::default());
    if args.json {
        println!(
            "{}",
            serde_json::json!({
                "lower_bound": report.lower_bound,
                "upper_bound": report.upper_bound,
                "time_s": report.time_s,
                "alpha_vectors": report.alpha_vectors,
                "converged": report.converged,
            })
        );
    } else {
        println!(
            "model {} : {} states, {} actions, {} observations (loaded in {load_s:.3} s)",
            path.display(),
            model.num_states(),
            model.num_actions(),
            model.num_observations()
        );
        println!(" Time (s) | #Trial | #Backup | LBound | UBound | Precision | #Alphas | #Beliefs");
        println!(
            " {:.2} | {} | {} | {:.6} | {:.6} | {:.6} | {} | {}",
            report.time_s,
            report.trials,
            report.backups,
            report.lower_bound,
            report.upper_bound,
            report.upper_bound - report.lower_bound,
            report.alpha_vectors,
            report.belief_nodes
        );
        println!(
            "{}",
            if report.converged {
                "target precision reached"
            } else {
                "stopped by the budget before the target precision"
            }
        );
    }
    if let Some(out) = &args.out {
        write_policy(&solver.policy(), &path, out, args.format)?;
        if !args.json {
            println!("policy written to {}", out.display());
        }
    }
    Ok(())
}

fn write_policy(
    policy: &sarp_pomdp::AlphaPolicy,
    model: &Path,
    out: &Path,
    format: Option<PolicyFormat>,
) -> Result<()> {
    let format = format.unwrap_or(if out.extension().is_some_and(|e| e == "policy") {
        PolicyFormat::Sarsop
    } else {
        PolicyFormat::Json
    });
    let file = std::fs::File::create(out).with_context(|| format!("creating {}", out.display()))?;
    match format {
        PolicyFormat::Json => {
            use std::io::Write;
            let mut w = std::io::BufWriter::new(file);
            w.write_all(policy.to_json().as_bytes())
                .and_then(|_| w.flush())
        }
        PolicyFormat::Sarsop => policy.write_sarsop_xml(&model.display().to_string(), file),
    }
    .with_context(|| format!("writing {}", out.display()))
}
