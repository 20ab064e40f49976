//! `sarp bp`: marginals of a UAI network by loopy belief propagation (or exact inference), for
//! checking SARP's inference against other tools. The logic lives in `sarp_context`.

use std::path::PathBuf;

use anyhow::Context as _;
use sarp_context::{marginals_report, read_evidence, read_uai, BpOptions};

/// Arguments of `sarp bp`.
#[derive(Debug, clap::Args)]
pub struct BpArgs {
    /// The network, in the UAI `MARKOV` (or `BAYES`) format.
    pub network: PathBuf,
    /// Evidence in the UAI `.evid` format (`N v1 x1 ...`, or the older `1 N v1 x1 ...`).
    #[arg(long)]
    pub evidence: Option<PathBuf>,
    /// Exact marginals by variable elimination instead of BP.
    #[arg(long)]
    pub exact: bool,
    /// Print `{"marginals": [[...] per variable], "iterations", "converged"}`.
    #[arg(long)]
    pub json: bool,
    /// Message damping in [0, 1).
    #[arg(long, default_value_t = BpOptions::default().damping)]
    pub damping: f64,
    /// Stop when no message entry changes by more than this in a sweep.
    #[arg(long, default_value_t = BpOptions::default().tolerance)]
    pub tolerance: f64,
    /// Maximum number of BP sweeps.
    #[arg(long, default_value_t = BpOptions::default().max_iterations)]
    pub max_iterations: usize,
}

pub fn run(args: &BpArgs) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(&args.network)
        .with_context(|| format!("reading {}", args.network.display()))?;
    let graph = read_uai(&text).with_context(|| format!("parsing {}", args.network.display()))?;
    let evidence = match &args.evidence {
        Some(p) => {
            let t =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            read_evidence(&t, &graph).with_context(|| format!("parsing {}", p.display()))?
        }
        None => Vec::new(),
    };
    let opts = BpOptions {
        damping: args.damping,
        tolerance: args.tolerance,
        max_iterations: args.max_iterations,
    };
    let report = marginals_report(&graph, &evidence, args.exact, &opts)
        .context("inference on the network")?;
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print!("{}", report.to_text());
    }
    Ok(())
}
