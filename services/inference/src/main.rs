//! `inference`: the context model service.

use anyhow::Context;
use clap::Parser;
use sarp_bus::ZenohArgs;
use std::path::PathBuf;
use std::sync::Arc;

#[derive(Debug, Parser)]
#[command(name = "inference", version, about)]
struct Args {
    #[command(flatten)]
    zenoh: ZenohArgs,
    /// JSON settings: {"request_timeout_ms", "snapshot_timeout_ms"}.
    #[arg(long, value_name = "FILE")]
    service_config: Option<PathBuf>,
    /// Read `D` from this JSONL file instead of building it from the training floor plans.
    #[arg(long, value_name = "FILE")]
    dataset: Option<PathBuf>,
    /// Data directory; default `SARP_DATA_DIR` or ../shared/data.
    #[arg(long)]
    data_dir: Option<PathBuf>,
    /// This instance's name (status and liveliness keys).
    #[arg(long, default_value = "0")]
    instance: String,
}

#[tokio::main(flavor = "multi_thread")]
async fn main() -> anyhow::Result<()> {
    sarp_bus::service::init_tracing();
    let args = Args::parse();
    let settings: inference::InferenceSettings =
        sarp_bus::service::load_settings(args.service_config.as_deref())?;
    let dataset = match &args.dataset {
        Some(path) => sarp_context::SceneGraphDataset::load_jsonl(path)
            .with_context(|| format!("loading the dataset {}", path.display()))?,
        None => {
            let config = sarp_eval::SetupConfig {
                data_dir: args.data_dir.clone(),
                ..Default::default()
            };
            let setup = sarp_eval::Setup::load(config)
                .context("building D from the training floor plans")?;
            inference::dataset_from_training(&setup)
        }
    };
    let ctx = sarp_bus::service::open_service(&args.zenoh, "inference", &args.instance).await?;
    inference::run(ctx, Arc::new(dataset), settings).await?;
    Ok(())
}
