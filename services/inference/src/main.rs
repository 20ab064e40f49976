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
            let dir = sarp_world::DataDir::resolve(args.data_dir.clone())?;
            let world = sarp_world::World::load(&dir).context("loading the floor plans")?;
            sarp_sim::training_dataset(&world, &sarp_sim::default_training())
                .context("building D from the training floor plans")?
        }
    };
    let ctx = args.service.open("inference").await?;
    inference::run(ctx, Arc::new(dataset), settings).await?;
    Ok(())
}
