//! `perception-relay`: validates raw scene graphs and forwards them as local scene graphs.

use anyhow::Context;
use clap::Parser;
use sarp_bus::ZenohArgs;
use std::path::PathBuf;

#[derive(Debug, Parser)]
#[command(name = "perception-relay", version, about)]
struct Args {
    #[command(flatten)]
    zenoh: ZenohArgs,
    /// Data directory (for the AI2-THOR label vocabulary); default `SARP_DATA_DIR` or ../shared/data.
    #[arg(long)]
    data_dir: Option<PathBuf>,
    /// This instance's name (status and liveliness keys).
    #[arg(long, default_value = "0")]
    instance: String,
}

#[tokio::main(flavor = "multi_thread")]
async fn main() -> anyhow::Result<()> {
    sarp_bus::service::init_tracing();
    let args = Args::parse();
    let dir = sarp_world::DataDir::resolve(args.data_dir.clone())?;
    let layouts = sarp_world::Layouts::load(&dir.layouts())
        .with_context(|| format!("loading {}", dir.layouts().display()))?;
    let ctx =
        sarp_bus::service::open_service(&args.zenoh, "perception-relay", &args.instance).await?;
    let bus = ctx.bus.clone();
    perception_relay::run(ctx, layouts.labels()).await?;
    drop(bus);
    Ok(())
}
