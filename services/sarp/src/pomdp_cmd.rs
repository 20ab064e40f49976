//! `sarp pomdp export`: write SARP's target-search POMDP in Cassandra's `.pomdp` format.

use anyhow::{bail, Context, Result};
use sarp_pomdp::target_search::{
    ObjectDetector, TargetSearchModel, TargetSearchParams, WaypointGraph,
};
use std::io::Write;
use std::path::PathBuf;

/// Arguments of `sarp pomdp`.
#[derive(Debug, clap::Args)]
pub struct PomdpArgs {
    #[command(subcommand)]
    pub command: PomdpCommand,
}

/// Subcommands of `sarp pomdp`.
#[derive(Debug, clap::Subcommand)]
pub enum PomdpCommand {
    /// Build the target-search model from a waypoint graph and print it as .pomdp text.
    Export(ExportArgs),
}

/// Arguments of `sarp pomdp export`.
#[derive(Debug, clap::Args)]
pub struct ExportArgs {
    /// Waypoint-graph JSON: {"waypoints":[{"name":"l0","x":0.0,"z":0.0},...],
    /// "edges":[[0,1],...], "distances":[[...],...] (optional; else shortest paths over the
    /// edges with Euclidean lengths)}. Needs --tpr and --fpr.
    #[arg(long, conflicts_with_all = ["scene", "target"], required_unless_present = "scene")]
    pub graph: Option<PathBuf>,
    /// An AI2-THOR floor plan (e.g. FloorPlan1): its waypoints, and the detector's measured
    /// rates for --target, give exactly the model the evaluation solves.
    #[arg(long, requires = "target")]
    pub scene: Option<String>,
    /// The target object type (with --scene), e.g. Apple.
    #[arg(long, requires = "scene")]
    pub target: Option<String>,
    /// The data directory (with --scene); default `SARP_DATA_DIR`, then `../shared/data`.
    #[arg(long)]
    pub data_dir: Option<PathBuf>,
    /// Detector true-positive rate for the target class (with --graph).
    #[arg(long, required_unless_present = "scene")]
    pub tpr: Option<f64>,
    /// Detector false-positive rate for the target class (with --graph).
    #[arg(long, required_unless_present = "scene")]
    pub fpr: Option<f64>,
    /// Probability that a move to a neighbour succeeds.
    #[arg(long, default_value_t = 0.95)]
    pub p_move: f64,
    /// Cost per unit distance of a move.
    #[arg(long, default_value_t = 10.0)]
    pub move_cost: f64,
    /// The distance that costs --move-cost.
    #[arg(long, default_value_t = 1.0)]
    pub unit_distance: f64,
    /// Cost of looking again at the current waypoint (the paper's 10, as every `go`).
    #[arg(long, default_value_t = sarp_pomdp::target_search::PAPER_LOOK_COST)]
    pub stay_cost: f64,
    /// How a search ends: the paper's single `terminate` at the robot's waypoint (here) or a
    /// `report_j` action per waypoint (anywhere).
    #[arg(long, default_value = "here")]
    pub termination: sarp_pomdp::target_search::Termination,
    /// Reward of a correct report.
    #[arg(long, default_value_t = 100.0)]
    pub correct_report: f64,
    /// Reward of a wrong report.
    #[arg(long, default_value_t = -100.0, allow_hyphen_values = true)]
    pub wrong_report: f64,
    /// Discount factor.
    #[arg(long, default_value_t = 0.99)]
    pub discount: f64,
    /// Robot's start waypoint (index).
    #[arg(long, default_value_t = 0)]
    pub start: usize,
    /// Put the robot's waypoint into every observation (Detected_r2, ...): the robot is
    /// localised, and without this a failed move leaves its position uncertain to the policy.
    #[arg(long)]
    pub observe_robot: bool,
    /// H-2 variant: an extra non-target object with its detector rates, as TPR,FPR (repeatable).
    #[arg(long = "object")]
    pub objects: Vec<String>,
    /// Write here instead of standard output.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

fn parse_object(s: &str) -> Result<ObjectDetector> {
    let Some((t, f)) = s.split_once(',') else {
        bail!("--object {s}: expected TPR,FPR")
    };
    let tpr = t
        .trim()
        .parse()
        .with_context(|| format!("--object {s}: bad TPR"))?;
    let fpr = f
        .trim()
        .parse()
        .with_context(|| format!("--object {s}: bad FPR"))?;
    Ok(ObjectDetector { tpr, fpr })
}

/// Runs `sarp pomdp ...`.
pub fn run(args: &PomdpArgs) -> Result<()> {
    match &args.command {
        PomdpCommand::Export(a) => export(a),
    }
}

fn export(a: &ExportArgs) -> Result<()> {
    let model = match (&a.scene, &a.target, &a.graph) {
        (Some(scene), Some(target), _) => {
            let setup = sarp_eval::Setup::load(sarp_eval::SetupConfig {
                data_dir: a.data_dir.clone(),
                ..Default::default()
            })
            .context("loading the world and the detector rates")?;
            let (model, description) =
                sarp_eval::target_search_model_for(&setup, scene, target, a.start)?;
            eprintln!("{description}");
            model
        }
        (_, _, Some(graph)) => from_graph(a, graph)?,
        _ => bail!("give --graph FILE (with --tpr, --fpr) or --scene FloorPlanN --target TYPE"),
    };
    write_model(a, &model)
}

fn from_graph(a: &ExportArgs, path: &std::path::Path) -> Result<TargetSearchModel> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let graph =
        WaypointGraph::from_json(&text).with_context(|| format!("in {}", path.display()))?;
    let (Some(tpr), Some(fpr)) = (a.tpr, a.fpr) else {
        bail!("--graph needs --tpr and --fpr");
    };
    let params = TargetSearchParams {
        tpr,
        fpr,
        p_move: a.p_move,
        move_cost: a.move_cost,
        unit_distance: a.unit_distance,
        stay_cost: a.stay_cost,
        correct_report: a.correct_report,
        wrong_report: a.wrong_report,
        discount: a.discount,
        start: a.start,
        observe_robot: a.observe_robot,
        termination: a.termination,
    };
    let objects = a
        .objects
        .iter()
        .map(|s| parse_object(s))
        .collect::<Result<Vec<_>>>()?;
    Ok(TargetSearchModel::build_with_objects(
        &graph, &params, &objects,
    )?)
}

fn write_model(a: &ExportArgs, model: &TargetSearchModel) -> Result<()> {
    match &a.out {
        Some(path) => {
            let f = std::fs::File::create(path)
                .with_context(|| format!("creating {}", path.display()))?;
            sarp_pomdp::cassandra::write(model.pomdp(), f)
                .with_context(|| format!("writing {}", path.display()))?;
        }
        None => {
            let stdout = std::io::stdout();
            let mut lock = stdout.lock();
            sarp_pomdp::cassandra::write(model.pomdp(), &mut lock)
                .context("writing to standard output")?;
            lock.flush()?;
        }
    }
    Ok(())
}
