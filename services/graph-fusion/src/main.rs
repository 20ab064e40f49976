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
    /// Forget an instance seen once after N more fused images that did not match it (mostly
    /// the detector's false positives); `off` keeps every instance. Overrides the settings'
    /// `forget_after_images` (default 2000).
    #[arg(long, value_name = "N|off", value_parser = parse_window)]
    forget_after_images: Option<Window>,
}

/// `--forget-after-images`: a count of at least 1, or `off`.
#[derive(Debug, Clone, Copy)]
struct Window(Option<u64>);

fn parse_window(s: &str) -> Result<Window, String> {
    if s == "off" {
        return Ok(Window(None));
    }
    match s.parse::<u64>() {
        Ok(n) if n >= 1 => Ok(Window(Some(n))),
        _ => Err(format!("{s:?} is not a count of at least 1 or `off`")),
    }
}

#[tokio::main(flavor = "multi_thread")]
async fn main() -> anyhow::Result<()> {
    sarp_bus::service::init_tracing();
    let args = Args::parse();
    let mut settings: graph_fusion::FusionSettings = args.service.settings()?;
    if let Some(dir) = args.state_dir {
        settings.state_dir = Some(dir);
    }
    if let Some(Window(w)) = args.forget_after_images {
        settings.forget_after_images = w;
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
