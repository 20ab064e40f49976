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
    /// The camera's range in the floor plane (metres): an instance within it that an image
    /// does not detect counts a miss, and one that images keep missing is forgotten (an
    /// existence score, `sarp_fusion::MissForgetting`). Default 1.5, the simulated 360-degree
    /// camera; a camera that does not see that far all round must give less, or `off`.
    /// Overrides the settings' `view_range_m`.
    #[arg(long, value_name = "M|off", value_parser = parse_range)]
    view_range_m: Option<Range>,
}

/// `--view-range-m`: a positive distance, or `off`.
#[derive(Debug, Clone, Copy)]
struct Range(Option<f64>);

fn parse_range(s: &str) -> Result<Range, String> {
    if s == "off" {
        return Ok(Range(None));
    }
    match s.parse::<f64>() {
        Ok(m) if m.is_finite() && m > 0.0 => Ok(Range(Some(m))),
        _ => Err(format!(
            "{s:?} is not a positive distance in metres or `off`"
        )),
    }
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
    if let Some(Range(m)) = args.view_range_m {
        settings.view_range_m = m;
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
