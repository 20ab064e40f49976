//! `policy`: solved POMDP policies and shared beliefs driving the robots of each task.

use anyhow::Context;
use clap::Parser;
use sarp_bus::ZenohArgs;
use std::path::PathBuf;
use std::sync::Arc;

#[derive(Debug, Parser)]
#[command(name = "policy", version, about)]
struct Args {
    #[command(flatten)]
    zenoh: ZenohArgs,
    /// JSON settings: {"carry_bias", "max_rounds", "observation_timeout_ms", "fusion_timeout_ms", "likelihood_timeout_ms"}.
    #[arg(long, value_name = "FILE")]
    service_config: Option<PathBuf>,
    /// Data directory; default `SARP_DATA_DIR` or ../shared/data.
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
    let settings: policy::PolicySettings =
        sarp_bus::service::load_settings(args.service_config.as_deref())?;
    let setup = sarp_eval::Setup::load(sarp_eval::SetupConfig {
        data_dir: args.data_dir.clone(),
        ..Default::default()
    })
    .context("loading the world and the detector rates")?;
    let ctx = sarp_bus::service::open_service(&args.zenoh, "policy", &args.instance).await?;
    policy::run(ctx, Arc::new(setup), settings).await?;
    Ok(())
}
