//! `graph-fusion`: the global scene graph service.

use clap::Parser;
use sarp_bus::service::ServiceArgs;

#[derive(Debug, Parser)]
#[command(name = "graph-fusion", version, about)]
struct Args {
    #[command(flatten)]
    service: ServiceArgs,
    /// Keep the graph in DIR across restarts (a delta log and snapshots; overrides the
    /// settings' `state_dir`). Restarted, also after kill -9, fusion comes back at the last
    /// version it published.
    #[arg(long, value_name = "DIR")]
    state_dir: Option<std::path::PathBuf>,
}

#[tokio::main(flavor = "multi_thread")]
async fn main() -> anyhow::Result<()> {
    sarp_bus::service::init_tracing();
    let args = Args::parse();
    let mut settings: graph_fusion::FusionSettings = args.service.settings()?;
    if let Some(dir) = args.state_dir {
        settings.state_dir = Some(dir);
    }
    let ctx = args.service.open("graph-fusion").await?;
    let graph = graph_fusion::run(ctx, settings).await?;
    tracing::info!(
        version = graph.version(),
        instances = graph.len(),
        "graph fusion stopped"
    );
    Ok(())
}
