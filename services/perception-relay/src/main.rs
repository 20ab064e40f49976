//! `perception-relay`: validates raw scene graphs and forwards them as local scene graphs.

use anyhow::Context;
use clap::Parser;
use sarp_bus::service::ServiceArgs;
use std::path::PathBuf;

#[derive(Debug, Parser)]
#[command(name = "perception-relay", version, about)]
struct Args {
    #[command(flatten)]
    service: ServiceArgs,
    /// Data directory (for the AI2-THOR label vocabulary); default `SARP_DATA_DIR` or ../shared/data.
    #[arg(long)]
    data_dir: Option<PathBuf>,
}

#[tokio::main(flavor = "multi_thread")]
async fn main() -> anyhow::Result<()> {
    sarp_bus::service::init_tracing();
    let args = Args::parse();
    // The relay has no settings; a --service-config file must be `{}`. Checked first: a
    // mistake in the arguments is reported before anything is loaded.
    let _: sarp_bus::service::NoSettings = args.service.settings()?;
    args.service.zenoh.to_config()?;
    let dir = sarp_world::DataDir::resolve(args.data_dir.clone())?;
    let layouts = sarp_world::Layouts::load(&dir.layouts())
        .with_context(|| format!("loading {}", dir.layouts().display()))?;
    let ctx = args.service.open("perception-relay").await?;
    let bus = ctx.bus.clone();
    perception_relay::run(ctx, layouts.labels()).await?;
    drop(bus);
    Ok(())
}
