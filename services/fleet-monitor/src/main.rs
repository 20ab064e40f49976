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
    /// Serve the live view over the Foxglove WebSocket protocol (Foxglove: Open connection,
    /// `ws://ADDR`): the topics of `sarp mcap foxglove` as the fleet runs. `--foxglove-ws`
    /// alone is 127.0.0.1:8765, a bare port is on 127.0.0.1; any other address is served as
    /// given.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
    foxglove_ws: Option<String>,
    /// Frames a slow Foxglove client may have waiting before its oldest are dropped (and
    /// counted: status extra `foxglove_ws.dropped`).
    #[arg(long, default_value_t = fleet_monitor::foxglove_ws::DEFAULT_QUEUE)]
    foxglove_ws_queue: usize,
    /// The data directory (the task's map on the dashboard and `/map` of the live view); else
    /// `SARP_DATA_DIR`, else `../shared/data`. Without one there is no map.
    #[arg(long)]
    data_dir: Option<std::path::PathBuf>,
    /// The site its tasks run in (the views draw the site's waypoints as the map).
    #[arg(long, value_name = "FILE")]
    site: Option<std::path::PathBuf>,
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
            let addr = listen_addr("--http", a)?;
            let l = tokio::net::TcpListener::bind(addr)
                .await
                .with_context(|| format!("--http {a}: cannot listen on {addr}"))?;
            eprintln!("fleet-monitor: dashboard on http://{}/", l.local_addr()?);
            Some(l)
        }
    };
    let foxglove_ws = match &args.foxglove_ws {
        None => None,
        Some(a) => {
            let addr = listen_addr("--foxglove-ws", a)?;
            let l = tokio::net::TcpListener::bind(addr)
                .await
                .with_context(|| format!("--foxglove-ws {a}: cannot listen on {addr}"))?;
            eprintln!(
                "fleet-monitor: Foxglove live view on ws://{}/",
                l.local_addr()?
            );
            Some(l)
        }
    };
    // Both views draw the task's map from the world.
    let world = if dashboard.is_some() || foxglove_ws.is_some() {
        load_world(args.data_dir.clone(), args.site.as_deref())
    } else {
        None
    };
    let maps = || world.clone().map(recorder::foxglove::map_source);
    let foxglove_ws = foxglove_ws.map(|l| {
        let options = fleet_monitor::foxglove_ws::LiveOptions {
            queue: args.foxglove_ws_queue,
            maps: maps(),
            ..Default::default()
        };
        (l, options)
    });
    let ctx = args.service.open("fleet-monitor").await?;
    let views = fleet_monitor::Views {
        maps: dashboard.as_ref().and_then(|_| maps()),
        dashboard,
        foxglove_ws,
    };
    fleet_monitor::run_with_views(ctx, settings, views).await?;
    Ok(())
}

/// `8080` -> 127.0.0.1:8080 (loopback unless the user names another address).
fn listen_addr(flag: &str, a: &str) -> anyhow::Result<std::net::SocketAddr> {
    if let Ok(port) = a.parse::<u16>() {
        return Ok(std::net::SocketAddr::from(([127, 0, 0, 1], port)));
    }
    a.parse().with_context(|| {
        format!("{flag} {a}: expected ADDRESS:PORT (e.g. 127.0.0.1:8080) or a port")
    })
}

/// The world `/map` is drawn from; the live view goes on without `/map` when it is missing.
fn load_world(
    flag: Option<std::path::PathBuf>,
    site: Option<&std::path::Path>,
) -> Option<std::sync::Arc<sarp_world::World>> {
    let loaded = sarp_world::DataDir::resolve(flag)
        .and_then(|d| sarp_world::World::load(&d))
        .and_then(|w| w.with_site_file(site));
    match loaded {
        Ok(w) => Some(std::sync::Arc::new(w)),
        Err(e) => {
            tracing::warn!(error = %e, "no world: the dashboard and the live view have no map");
            None
        }
    }
}
