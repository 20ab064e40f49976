//! `graph-fusion`: the global scene graph service.

use clap::Parser;
use sarp_bus::service::ServiceArgs;

#[derive(Debug, Parser)]
#[command(name = "graph-fusion", version, about)]
struct Args {
    #[command(flatten)]
    service: ServiceArgs,
}

#[tokio::main(flavor = "multi_thread")]
async fn main() -> anyhow::Result<()> {
    sarp_bus::service::init_tracing();
    let args = Args::parse();
    let settings: graph_fusion::FusionSettings = args.service.settings()?;
    let ctx = args.service.open("graph-fusion").await?;
    let graph = graph_fusion::run(ctx, settings).await?;
    tracing::info!(
        version = graph.version(),
        instances = graph.len(),
        "graph fusion stopped"
    );
    Ok(())
}
