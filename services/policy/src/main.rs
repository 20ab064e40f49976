//! `policy`: solved POMDP policies and shared beliefs driving the robots of each task.

use anyhow::Context;
use clap::Parser;
use sarp_bus::service::ServiceArgs;
use std::path::PathBuf;
use std::sync::Arc;

#[derive(Debug, Parser)]
#[command(name = "policy", version, about)]
struct Args {
    #[command(flatten)]
    service: ServiceArgs,
    /// Data directory; default `SARP_DATA_DIR` or ../shared/data.
    #[arg(long)]
    data_dir: Option<PathBuf>,
}

#[tokio::main(flavor = "multi_thread")]
async fn main() -> anyhow::Result<()> {
    sarp_bus::service::init_tracing();
    let args = Args::parse();
    let settings: policy::PolicySettings = args.service.settings()?;
    let setup = sarp_eval::Setup::load(sarp_eval::SetupConfig {
        data_dir: args.data_dir.clone(),
        ..Default::default()
    })
    .context("loading the world and the detector rates")?;
    let ctx = args.service.open("policy").await?;
    policy::run(ctx, Arc::new(setup), settings).await?;
    Ok(())
}
