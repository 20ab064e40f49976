//! `inference`: the context model service.

use anyhow::Context;
use clap::Parser;
use sarp_bus::service::ServiceArgs;
use std::path::PathBuf;
use std::sync::Arc;

#[derive(Debug, Parser)]
#[command(name = "inference", version, about)]
struct Args {
    #[command(flatten)]
    service: ServiceArgs,
    /// Read `D` from this JSONL file instead of building it from the training floor plans.
    #[arg(long, value_name = "FILE")]
    dataset: Option<PathBuf>,
    /// Data directory; default `SARP_DATA_DIR` or ../shared/data.
    #[arg(long)]
    data_dir: Option<PathBuf>,
}

#[tokio::main(flavor = "multi_thread")]
async fn main() -> anyhow::Result<()> {
    sarp_bus::service::init_tracing();
    let args = Args::parse();
    let settings: inference::InferenceSettings = args.service.settings()?;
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
    let ctx = args.service.open("inference").await?;
    inference::run(ctx, Arc::new(dataset), settings).await?;
    Ok(())
}
