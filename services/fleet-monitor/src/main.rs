//! `fleet-monitor`: presence, task progress, rates, latency and loss of a fleet.

use clap::Parser;
use sarp_bus::ZenohArgs;
use std::path::PathBuf;

#[derive(Debug, Parser)]
#[command(name = "fleet-monitor", version, about)]
struct Args {
    #[command(flatten)]
    zenoh: ZenohArgs,
    /// JSON settings: {"summary_period_ms", "print"}.
    #[arg(long, value_name = "FILE")]
    service_config: Option<PathBuf>,
    /// This instance's name (status and liveliness keys).
    #[arg(long, default_value = "0")]
    instance: String,
}

#[tokio::main(flavor = "multi_thread")]
async fn main() -> anyhow::Result<()> {
    sarp_bus::service::init_tracing();
    let args = Args::parse();
    let settings: fleet_monitor::MonitorSettings =
        sarp_bus::service::load_settings(args.service_config.as_deref())?;
    let ctx = sarp_bus::service::open_service(&args.zenoh, "fleet-monitor", &args.instance).await?;
    fleet_monitor::run(ctx, settings).await?;
    Ok(())
}
