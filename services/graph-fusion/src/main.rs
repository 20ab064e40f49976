//! `graph-fusion`: the global scene graph service.

use clap::Parser;
use sarp_bus::ZenohArgs;
use std::path::PathBuf;

#[derive(Debug, Parser)]
#[command(name = "graph-fusion", version, about)]
struct Args {
    #[command(flatten)]
    zenoh: ZenohArgs,
    /// JSON settings: {"cell_size_m", "match_radius_m", "min_score"}.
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
    let settings: graph_fusion::FusionSettings =
        sarp_bus::service::load_settings(args.service_config.as_deref())?;
    let ctx = sarp_bus::service::open_service(&args.zenoh, "graph-fusion", &args.instance).await?;
    let graph = graph_fusion::run(ctx, settings).await?;
    tracing::info!(
        version = graph.version(),
        instances = graph.len(),
        "graph fusion stopped"
    );
    Ok(())
}
