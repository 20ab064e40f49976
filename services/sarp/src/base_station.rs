//! `sarp base-station`: the perception relay, graph fusion, inference and the policy in one
//! process, on one Zenoh session (`sarp_system::run_base_station`), for a deployment that
//! would otherwise run them as four processes. Each service reads the same settings file as
//! its own binary's `--service-config`.

use anyhow::Context;
use clap::Args;
use sarp_bus::service::load_settings;
use sarp_bus::ZenohArgs;
use std::path::PathBuf;
use std::sync::Arc;

#[derive(Debug, Args)]
pub struct BaseStationArgs {
    #[command(flatten)]
    zenoh: ZenohArgs,
    /// Data directory; default `SARP_DATA_DIR` or ../shared/data.
    #[arg(long)]
    data_dir: Option<PathBuf>,
    /// The site the base station's tasks run in (every service of the fleet holds the same
    /// file); tasks name it by its hash (`site:<hash>`).
    #[arg(long, value_name = "FILE")]
    site: Option<PathBuf>,
    /// Graph fusion's settings (JSON, as `graph-fusion --service-config`).
    #[arg(long, value_name = "FILE")]
    fusion_config: Option<PathBuf>,
    /// Inference's settings (JSON, as `inference --service-config`).
    #[arg(long, value_name = "FILE")]
    inference_config: Option<PathBuf>,
    /// The policy's settings (JSON, as `policy --service-config`).
    #[arg(long, value_name = "FILE")]
    policy_config: Option<PathBuf>,
}

pub fn run(args: &BaseStationArgs) -> anyhow::Result<()> {
    // Mistakes in the arguments are reported before anything is loaded.
    let settings = sarp_system::BaseStationSettings {
        fusion: load_settings(args.fusion_config.as_deref()).context("--fusion-config")?,
        inference: load_settings(args.inference_config.as_deref()).context("--inference-config")?,
        policy: load_settings(args.policy_config.as_deref()).context("--policy-config")?,
    };
    settings
        .inference
        .context()
        .map_err(|e| anyhow::anyhow!("--inference-config: {e}"))?;
    settings.policy.method().context("--policy-config")?;
    settings.policy.coordination().context("--policy-config")?;
    settings.policy.first_look().context("--policy-config")?;
    settings.policy.turn_order().context("--policy-config")?;
    args.zenoh.to_config()?;
    let setup = Arc::new(sarp_system::load_setup(
        args.data_dir.clone(),
        args.site.as_deref(),
    )?);
    crate::runtime()?.block_on(async {
        let stop = sarp_bus::service::Shutdown::on_signals();
        sarp_system::run_base_station(&args.zenoh, setup, settings, stop).await
    })
}
