//! `fleet-monitor`: presence, task progress, rates, latency and loss of a fleet.

use clap::Parser;
use sarp_bus::service::ServiceArgs;

#[derive(Debug, Parser)]
#[command(name = "fleet-monitor", version, about)]
struct Args {
    #[command(flatten)]
    service: ServiceArgs,
}

#[tokio::main(flavor = "multi_thread")]
async fn main() -> anyhow::Result<()> {
    sarp_bus::service::init_tracing();
    let args = Args::parse();
    let settings: fleet_monitor::MonitorSettings = args.service.settings()?;
    let ctx = args.service.open("fleet-monitor").await?;
    fleet_monitor::run(ctx, settings).await?;
    Ok(())
}
