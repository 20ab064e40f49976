//! `fleet-monitor`: presence, task progress, rates, latency and loss of a fleet.

use clap::Parser;
use sarp_bus::service::ServiceArgs;

#[derive(Debug, Parser)]
#[command(name = "fleet-monitor", version, about)]
struct Args {
    /// Print the JSON summary every period (JSON lines, for scripts) instead of a short status
    /// line whenever it changes.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    service: ServiceArgs,
}

#[tokio::main(flavor = "multi_thread")]
async fn main() -> anyhow::Result<()> {
    sarp_bus::service::init_tracing();
    let args = Args::parse();
    let mut settings: fleet_monitor::MonitorSettings = args.service.settings()?;
    settings.json |= args.json;
    let ctx = args.service.open("fleet-monitor").await?;
    fleet_monitor::run(ctx, settings).await?;
    Ok(())
}
