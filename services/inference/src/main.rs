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
    /// Where CALC phi's counts come from: `vg` (Visual Genome co-occurrence counts, the
    /// paper's dataset) or `views` (local views of the training floor plans).
    #[arg(long, default_value = "vg")]
    context_dataset: sarp_context::DatasetSource,
    /// Read the views dataset `D` from this JSONL file instead of building it from the
    /// training floor plans (implies `--context-dataset views`).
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
    settings
        .context()
        .map_err(|e| anyhow::anyhow!("--service-config: {e}"))?;
    // A mistake in the arguments is reported before anything is loaded.
    args.service.zenoh.to_config()?;
    let dataset = match (&args.dataset, args.context_dataset) {
        (Some(path), _) => sarp_context::ContextData::Views(
            sarp_context::SceneGraphDataset::load_jsonl(path)
                .with_context(|| format!("loading the dataset {}", path.display()))?,
        ),
        (None, sarp_context::DatasetSource::Vg) => {
            let dir = sarp_world::DataDir::resolve(args.data_dir.clone())?;
            sarp_context::ContextData::vg_from_dir(dir.path()).with_context(|| {
                format!(
                    "loading {}",
                    dir.path().join(sarp_context::VG_FILE).display()
                )
            })?
        }
        (None, sarp_context::DatasetSource::Views) => {
            let dir = sarp_world::DataDir::resolve(args.data_dir.clone())?;
            let world = sarp_world::World::load(&dir).context("loading the floor plans")?;
            sarp_context::ContextData::Views(
                sarp_sim::training_dataset(&world, &sarp_sim::default_training())
                    .context("building D from the training floor plans")?,
            )
        }
    };
    let ctx = args.service.open("inference").await?;
    inference::run(ctx, Arc::new(dataset), settings).await?;
    Ok(())
}
