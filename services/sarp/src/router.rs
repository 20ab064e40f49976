//! `sarp router`: a Zenoh router in this process, for users without `zenohd`.
//!
//! It reads the same JSON5 config as `zenohd` 1.10.2 (listen endpoints, scouting, timestamping,
//! `transport/auth/usrpwd` and `access_control`), so one file under `deployments/` serves both.
//! Relative paths inside the config (the usrpwd `dictionary_file`) are resolved by Zenoh
//! against the current directory, as `zenohd` does: run it from the repository root.

use anyhow::{anyhow, bail};
use clap::Args;
use sarp_bus::{Mode, ZenohArgs};
use std::time::Duration;

#[derive(Debug, Args)]
pub struct RouterArgs {
    #[command(flatten)]
    zenoh: ZenohArgs,
    /// Stop after this many seconds (default: run until SIGINT/SIGTERM).
    #[arg(long, value_name = "SECONDS")]
    run_for: Option<f64>,
}

pub fn run(args: &RouterArgs) -> anyhow::Result<()> {
    crate::runtime()?.block_on(router(args))
}

async fn router(args: &RouterArgs) -> anyhow::Result<()> {
    let mut zargs = args.zenoh.clone();
    match zargs.mode {
        None => zargs.mode = Some(Mode::Router),
        Some(Mode::Router) => {}
        Some(m) => bail!("--mode {}: `sarp router` only runs a router", m.as_str()),
    }
    let config = zargs.to_config()?;
    let session = zenoh::open(config).await.map_err(|e| {
        anyhow!(
            "cannot start the router{}: {e}",
            args.zenoh
                .config
                .as_ref()
                .map(|p| format!(" from {}", p.display()))
                .unwrap_or_default()
        )
    })?;
    let zid = session.info().zid().await;
    tracing::info!(%zid, "router up");
    // One line on stdout that launchers and scripts can wait for.
    println!("router {zid} up");
    let shutdown = sarp_bus::service::Shutdown::on_signals();
    match args.run_for {
        Some(s) if s.is_finite() && s >= 0.0 => {
            tokio::select! {
                _ = shutdown.wait() => {}
                _ = tokio::time::sleep(Duration::from_secs_f64(s)) => {}
            }
        }
        Some(s) => bail!("--run-for {s}: expected a non-negative number of seconds"),
        None => shutdown.wait().await,
    }
    tracing::info!("router stopping");
    let _ = tokio::time::timeout(Duration::from_secs(5), session.close()).await;
    Ok(())
}
