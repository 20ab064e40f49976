//! `sim-robot`: a simulated robot in an AI2-THOR floor plan.

use anyhow::Context;
use clap::Parser;
use sarp_bus::ZenohArgs;
use std::path::PathBuf;
use std::sync::Arc;

#[derive(Debug, Parser)]
#[command(name = "sim-robot", version, about)]
struct Args {
    #[command(flatten)]
    zenoh: ZenohArgs,
    /// The robot's id (a key chunk). Repeatable: several robots in one process (a simulated
    /// fleet, e.g. for soak tests), each with its own Zenoh session, sharing one world.
    #[arg(long, default_value = "r1")]
    robot: Vec<String>,
    /// The floor plan it stands in.
    #[arg(long, default_value = "FloorPlan1")]
    scene: String,
    /// Index of the ALFRED placement among the floor plan's trials (default 0).
    #[arg(long, conflicts_with = "seed")]
    placement: Option<usize>,
    /// Stand in the placement that `sarp search --seed SEED` (and `sarp task --seed SEED`)
    /// draws, so a deployment's search is the embedded one.
    #[arg(long)]
    seed: Option<u64>,
    /// With `--seed`: the target type `sarp task --target` names (it narrows the draw).
    #[arg(long, requires = "seed")]
    target: Option<String>,
    /// Data directory; default `SARP_DATA_DIR` or ../shared/data.
    #[arg(long)]
    data_dir: Option<PathBuf>,
}

#[tokio::main(flavor = "multi_thread")]
async fn main() -> anyhow::Result<()> {
    sarp_bus::service::init_tracing();
    let args = Args::parse();
    // A mistake in the arguments is reported before anything is loaded.
    args.zenoh.to_config()?;
    // A simulated robot needs the world only: no detector rates, no dataset.
    let dir = sarp_world::DataDir::resolve(args.data_dir.clone())?;
    let world = sarp_world::World::load(&dir).context("loading the world")?;
    let placement = match (args.placement, args.seed) {
        (Some(p), _) => p,
        (None, Some(seed)) => {
            let draw = sarp_sim::TrialDraw {
                target: args.target.as_deref(),
            };
            sarp_sim::sample_trial(&world, &args.scene, draw, seed, 0)?.placement
        }
        (None, None) => 0,
    };
    let sim = sim_robot::SimWorld {
        world: Arc::new(world),
        detector: sarp_sim::default_training().model,
        model: sarp_agent::ModelConfig::default(),
    };
    let shutdown = sarp_bus::service::Shutdown::on_signals();
    let mut robots = tokio::task::JoinSet::new();
    for id in &args.robot {
        let bus = sarp_bus::Bus::open(&args.zenoh, &format!("sim-robot.{id}")).await?;
        let ctx =
            sarp_bus::service::ServiceContext::for_robot(bus, "sim-robot", id, shutdown.clone());
        let settings = sim_robot::SimRobotSettings {
            robot_id: id.clone(),
            floor_plan: args.scene.clone(),
            placement,
        };
        let sim = sim.clone();
        let id = id.clone();
        robots.spawn(async move { (id, sim_robot::run(ctx, sim, settings).await) });
    }
    let mut failed = None;
    while let Some(done) = robots.join_next().await {
        match done {
            Ok((_, Ok(()))) => {}
            Ok((id, Err(e))) => {
                tracing::error!(robot = id, "stopped: {e:#}");
                failed.get_or_insert(anyhow::anyhow!("robot {id}: {e:#}"));
            }
            Err(e) => {
                failed.get_or_insert(anyhow::anyhow!("a robot task panicked: {e}"));
            }
        }
    }
    failed.map_or(Ok(()), Err)
}
