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
    /// The robot's id (a key chunk).
    #[arg(long, default_value = "r1")]
    robot: String,
    /// The floor plan it stands in.
    #[arg(long, default_value = "FloorPlan1")]
    scene: String,
    /// Index of the ALFRED placement among the floor plan's trials.
    #[arg(long, default_value_t = 0)]
    placement: usize,
    /// Data directory; default `SARP_DATA_DIR` or ../shared/data.
    #[arg(long)]
    data_dir: Option<PathBuf>,
}

#[tokio::main(flavor = "multi_thread")]
async fn main() -> anyhow::Result<()> {
    sarp_bus::service::init_tracing();
    let args = Args::parse();
    let setup = sarp_eval::Setup::load(sarp_eval::SetupConfig {
        data_dir: args.data_dir.clone(),
        ..Default::default()
    })
    .context("loading the world")?;
    let ctx = sarp_bus::service::open_service(&args.zenoh, "sim-robot", &args.robot).await?;
    let settings = sim_robot::SimRobotSettings {
        robot_id: args.robot.clone(),
        floor_plan: args.scene.clone(),
        placement: args.placement,
    };
    sim_robot::run(ctx, Arc::new(setup), settings).await
}
