//! `fleet-monitor`: presence, task progress, rates, latency and loss of a fleet.

use anyhow::Context;
use clap::Parser;
use sarp_bus::service::ServiceArgs;

#[derive(Debug, Parser)]
#[command(name = "fleet-monitor", version, about)]
struct Args {
    /// Print the JSON summary every period (JSON lines, for scripts) instead of a short status
    /// line whenever it changes.
    #[arg(long)]
    json: bool,
    /// Serve the fleet dashboard (one page, `/api/fleet`, live updates) on this address:
    /// `--http` alone is 127.0.0.1:8080, a bare port is on 127.0.0.1; any other address
    /// (e.g. 0.0.0.0:8080) is served as given.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8080")]
    http: Option<String>,
    #[command(flatten)]
    service: ServiceArgs,
}

#[tokio::main(flavor = "multi_thread")]
async fn main() -> anyhow::Result<()> {
    sarp_bus::service::init_tracing();
    let args = Args::parse();
    let mut settings: fleet_monitor::MonitorSettings = args.service.settings()?;
    settings.json |= args.json;
    let dashboard = match &args.http {
        None => None,
        Some(a) => {
            let addr = dashboard_addr(a)?;
            let l = tokio::net::TcpListener::bind(addr)
                .await
                .with_context(|| format!("--http {a}: cannot listen on {addr}"))?;
            eprintln!("fleet-monitor: dashboard on http://{}/", l.local_addr()?);
            Some(l)
        }
    };
    let ctx = args.service.open("fleet-monitor").await?;
    fleet_monitor::run_with_dashboard(ctx, settings, dashboard).await?;
    Ok(())
}

/// `8080` -> 127.0.0.1:8080 (loopback unless the user names another address).
fn dashboard_addr(a: &str) -> anyhow::Result<std::net::SocketAddr> {
    if let Ok(port) = a.parse::<u16>() {
        return Ok(std::net::SocketAddr::from(([127, 0, 0, 1], port)));
    }
    a.parse().with_context(|| {
        format!("--http {a}: expected ADDRESS:PORT (e.g. 127.0.0.1:8080) or a port")
    })
}
