//! `sarp bench`: every hot path of the system measured next to its ceiling, in one run.
//!
//! A figure alone says little on a shared 2-core machine: each bench therefore measures, in
//! the same run and on the same loopback links, the reference that bounds it (raw Zenoh
//! pub/sub of the same payloads, a bare `mcap::Writer` fed the same messages, the direct
//! library call) and reports the ratio. Targets are printed next to the figures;
//! the command fails only on errors, never on a figure (CI runs `sarp bench --quick`).
//!
//! Benches: `relay`, `fusion`, `recorder`, `decision`, `bridge`, `inference`, `soak`.

mod bridge;
mod cpu;
mod decision;
mod fusion;
mod inference;
mod net;
mod recorder;
mod relay;
mod soak;

use anyhow::Context;
use clap::{Args, ValueEnum};
use serde::Serialize;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

#[derive(Debug, Args)]
pub struct BenchArgs {
    /// A short run (fewer messages, rounds and sizes; under a minute) for CI smoke use.
    #[arg(long)]
    quick: bool,
    /// Print one JSON object (every figure, its ceiling, the ratio, the sample size).
    #[arg(long)]
    json: bool,
    /// Run only these benches (repeatable); default: all.
    #[arg(long, value_enum, value_name = "NAME")]
    only: Vec<BenchName>,
    /// Data directory; default `SARP_DATA_DIR` or ../shared/data.
    #[arg(long)]
    data_dir: Option<PathBuf>,
    /// The soak deployment (launched with `sarp launch`; run from the repository root).
    #[arg(long, default_value = "deployments/soak.deploy.json5")]
    soak_deployment: PathBuf,
    /// Concurrent tasks of 4 robots in the soak (its 20 robots hold at most 5). Its p99
    /// target (10 ms) is checked at 5; fewer show how latency grows with the base station's load.
    #[arg(long, default_value_t = soak::MAX_TASKS,
          value_parser = clap::value_parser!(u8).range(1..=i64::from(soak::MAX_TASKS)))]
    soak_tasks: u8,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum BenchName {
    Relay,
    Fusion,
    Recorder,
    Decision,
    Bridge,
    Inference,
    Soak,
}

impl BenchName {
    const ALL: [BenchName; 7] = [
        BenchName::Relay,
        BenchName::Fusion,
        BenchName::Recorder,
        BenchName::Decision,
        BenchName::Bridge,
        BenchName::Inference,
        BenchName::Soak,
    ];
    fn as_str(self) -> &'static str {
        match self {
            BenchName::Relay => "relay",
            BenchName::Fusion => "fusion",
            BenchName::Recorder => "recorder",
            BenchName::Decision => "decision",
            BenchName::Bridge => "bridge",
            BenchName::Inference => "inference",
            BenchName::Soak => "soak",
        }
    }
}

/// Whether a figure is better high (a rate) or low (a latency, a cost).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Better {
    Higher,
    Lower,
}

/// A target of the issue for one figure, checked and printed, never enforced.
#[derive(Debug, Clone, Serialize)]
pub struct Target {
    /// e.g. `ratio >= 0.5`, `p99 <= 2 ms`.
    pub text: String,
    pub met: bool,
}

/// One measured figure with its ceiling.
#[derive(Debug, Clone, Serialize)]
pub struct Figure {
    pub bench: &'static str,
    /// What exactly was measured, e.g. `bincode, 1 robot`.
    pub case: String,
    pub value: f64,
    pub unit: &'static str,
    pub better: Better,
    /// The reference measured in the same run, in the same unit.
    pub ceiling: Option<f64>,
    /// What the reference is.
    pub ceiling_what: String,
    /// value / ceiling for rates, ceiling / value for latencies and costs: 1.0 is as fast as
    /// the reference, below 1 slower.
    pub ratio: Option<f64>,
    /// Messages, calls or samples behind the figure.
    pub samples: u64,
    pub targets: Vec<Target>,
}

impl Figure {
    fn new(bench: BenchName, case: impl Into<String>, value: f64, unit: &'static str) -> Self {
        Self {
            bench: bench.as_str(),
            case: case.into(),
            value,
            unit,
            better: if unit.ends_with("/s") {
                Better::Higher
            } else {
                Better::Lower
            },
            ceiling: None,
            ceiling_what: String::new(),
            ratio: None,
            samples: 0,
            targets: Vec::new(),
        }
    }
    fn ceiling(mut self, value: f64, what: impl Into<String>) -> Self {
        self.ceiling = Some(value);
        self.ceiling_what = what.into();
        self.ratio = Some(match self.better {
            Better::Higher => self.value / value,
            Better::Lower => value / self.value,
        });
        self
    }
    fn samples(mut self, n: u64) -> Self {
        self.samples = n;
        self
    }
    fn target(mut self, text: impl Into<String>, met: bool) -> Self {
        self.targets.push(Target {
            text: text.into(),
            met,
        });
        self
    }
    /// The ratio target, `ratio >= min`.
    fn ratio_at_least(self, min: f64) -> Self {
        let met = self.ratio.is_some_and(|r| r >= min);
        self.target(format!("ratio >= {min}"), met)
    }
}

/// What the benches share: the loaded world and models (only when a bench needs them), the
/// run's size, and the figures so far (the fusion bench compares with the relay's).
pub struct Ctx {
    pub quick: bool,
    data_dir: Option<PathBuf>,
    setup: Option<Arc<sarp_system::SystemSetup>>,
    pub figures: Vec<Figure>,
    pub soak_deployment: PathBuf,
    pub soak_tasks: usize,
}

impl Ctx {
    /// The world, the planner and `D`, loaded once.
    pub fn setup(&mut self) -> anyhow::Result<Arc<sarp_system::SystemSetup>> {
        if self.setup.is_none() {
            let t = Instant::now();
            let setup = sarp_system::load_setup(self.data_dir.clone(), None)
                .context("loading the world and models")?;
            tracing::info!("setup loaded in {:.1} s", t.elapsed().as_secs_f64());
            self.setup = Some(Arc::new(setup));
        }
        Ok(self.setup.clone().expect("set above"))
    }
    /// `quick` or `full`.
    pub fn pick<T>(&self, quick: T, full: T) -> T {
        if self.quick {
            quick
        } else {
            full
        }
    }
    fn push(&mut self, f: Figure) {
        self.figures.push(f);
    }
}

/// The JSON output.
#[derive(Debug, Serialize)]
struct Report<'a> {
    quick: bool,
    profile: &'static str,
    cpus: usize,
    started_unix_s: u64,
    seconds: f64,
    figures: &'a [Figure],
}

pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
    let benches: Vec<BenchName> = if args.only.is_empty() {
        BenchName::ALL.to_vec()
    } else {
        BenchName::ALL
            .into_iter()
            .filter(|b| args.only.contains(b))
            .collect()
    };
    let mut ctx = Ctx {
        quick: args.quick,
        data_dir: args.data_dir.clone(),
        setup: None,
        figures: Vec::new(),
        soak_deployment: args.soak_deployment.clone(),
        soak_tasks: usize::from(args.soak_tasks),
    };
    let started = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let t0 = Instant::now();
    let rt = crate::runtime()?;
    for b in benches {
        let t = Instant::now();
        if !args.json {
            eprintln!("bench {} ...", b.as_str());
        }
        let before = ctx.figures.len();
        match b {
            BenchName::Relay => rt.block_on(relay::run(&mut ctx)),
            BenchName::Fusion => rt.block_on(fusion::run(&mut ctx)),
            BenchName::Recorder => rt.block_on(recorder::run(&mut ctx)),
            BenchName::Decision => rt.block_on(decision::run(&mut ctx)),
            BenchName::Bridge => rt.block_on(bridge::run(&mut ctx)),
            BenchName::Inference => inference::run(&mut ctx),
            BenchName::Soak => rt.block_on(soak::run(&mut ctx)),
        }
        .with_context(|| format!("bench {}", b.as_str()))?;
        if !args.json {
            print_table(&ctx.figures[before..]);
            eprintln!(
                "bench {} done in {:.1} s",
                b.as_str(),
                t.elapsed().as_secs_f64()
            );
        }
    }
    let seconds = t0.elapsed().as_secs_f64();
    if args.json {
        print_json(args.quick, started, seconds, &ctx.figures)
    } else {
        print_summary(args.quick, seconds, &ctx.figures);
        Ok(())
    }
}

/// The run as one JSON object ([`Report`]).
fn print_json(
    quick: bool,
    started_unix_s: u64,
    seconds: f64,
    figures: &[Figure],
) -> anyhow::Result<()> {
    let report = Report {
        quick,
        profile: if cfg!(debug_assertions) {
            "debug"
        } else {
            "release"
        },
        cpus: std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(0),
        started_unix_s,
        seconds,
        figures,
    };
    println!("{}", serde_json::to_string_pretty(&report)?);
    Ok(())
}

/// The closing lines: how many figures, the build, and the targets not met.
fn print_summary(quick: bool, seconds: f64, figures: &[Figure]) {
    println!();
    println!(
        "{} figures in {seconds:.1} s ({} build{})",
        figures.len(),
        if cfg!(debug_assertions) {
            "debug: use --release for figures"
        } else {
            "release"
        },
        if quick { ", --quick" } else { "" }
    );
    let missed: Vec<String> = figures
        .iter()
        .flat_map(|f| {
            f.targets
                .iter()
                .filter(|t| !t.met)
                .map(move |t| format!("{} {}: {}", f.bench, f.case, t.text))
        })
        .collect();
    if !missed.is_empty() {
        println!("targets not met: {}", missed.join("; "));
    }
}

fn fmt_value(v: f64, unit: &str) -> String {
    if unit == "ms" || unit == "us" {
        format!("{v:.3} {unit}")
    } else if v >= 100.0 {
        format!("{v:.0} {unit}")
    } else {
        format!("{v:.2} {unit}")
    }
}

fn print_table(figures: &[Figure]) {
    for f in figures {
        let ceiling = match f.ceiling {
            Some(c) => format!("{} ({})", fmt_value(c, f.unit), f.ceiling_what),
            None => "-".into(),
        };
        let ratio = f.ratio.map_or("-".into(), |r| format!("{r:.3}"));
        let targets: Vec<String> = f
            .targets
            .iter()
            .map(|t| format!("{} {}", t.text, if t.met { "ok" } else { "MISSED" }))
            .collect();
        println!(
            "{:<9} {:<38} {:>16}  vs {:<44} ratio {:>6}  n={:<7} {}",
            f.bench,
            f.case,
            fmt_value(f.value, f.unit),
            ceiling,
            ratio,
            f.samples,
            targets.join(", ")
        );
    }
}

/// The `p`-quantile (nearest rank) of `v`, sorted in place; NaN when empty.
pub fn quantile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        return f64::NAN;
    }
    v[(((v.len() - 1) as f64) * p).round() as usize]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ratio_is_one_at_the_ceiling_and_below_one_when_slower() {
        let rate = Figure::new(BenchName::Relay, "x", 50.0, "msg/s").ceiling(100.0, "raw");
        assert_eq!(rate.better, Better::Higher);
        assert!((rate.ratio.unwrap() - 0.5).abs() < 1e-12);
        let lat = Figure::new(BenchName::Decision, "x", 4.0, "ms").ceiling(1.0, "direct");
        assert_eq!(lat.better, Better::Lower);
        assert!((lat.ratio.unwrap() - 0.25).abs() < 1e-12);
        assert!(!lat.clone().ratio_at_least(0.5).targets[0].met);
        assert!(rate.ratio_at_least(0.5).targets[0].met);
    }

    #[test]
    fn quantiles_by_nearest_rank() {
        let mut v = vec![5.0, 1.0, 3.0, 2.0, 4.0];
        assert_eq!(quantile(&mut v, 0.5), 3.0);
        assert_eq!(quantile(&mut v, 1.0), 5.0);
        assert_eq!(quantile(&mut v, 0.0), 1.0);
        assert!(quantile(&mut [], 0.5).is_nan());
    }
}
