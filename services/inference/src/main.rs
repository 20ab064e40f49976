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
    /// Where the context prior's counts come from (`lambda0`, a task's start belief in a
    /// building the fleet knows): `views` (the default, chosen on the training houses: it
    /// ranks the target's room first far more often) or `vg`.
    #[arg(long, default_value_t = sarp_context::DEFAULT_PRIOR_DATASET)]
    prior_dataset: sarp_context::DatasetSource,
    /// Read the views dataset `D` from this JSONL file instead of building it from the
    /// training floor plans (implies `--context-dataset views`; the prior reads it too
    /// unless `--prior-dataset vg`).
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
    let bias_source = if args.dataset.is_some() {
        sarp_context::DatasetSource::Views
    } else {
        args.context_dataset
    };
    let load = |source| load_dataset(source, args.dataset.as_deref(), args.data_dir.clone());
    let bias = Arc::new(load(bias_source)?);
    // One source for both questions is loaded once.
    let prior = if args.prior_dataset == bias_source {
        bias.clone()
    } else {
        Arc::new(load(args.prior_dataset)?)
    };
    let datasets = inference::Datasets { bias, prior };
    let ctx = args.service.open("inference").await?;
    inference::run(ctx, datasets, settings).await?;
    Ok(())
}

/// One dataset: the views file if given (for `views`), else built or loaded from the data
/// directory.
fn load_dataset(
    source: sarp_context::DatasetSource,
    file: Option<&std::path::Path>,
    data_dir: Option<PathBuf>,
) -> anyhow::Result<sarp_context::ContextData> {
    Ok(match (file, source) {
        (Some(path), sarp_context::DatasetSource::Views) => sarp_context::ContextData::Views(
            sarp_context::SceneGraphDataset::load_jsonl(path)
                .with_context(|| format!("loading the dataset {}", path.display()))?,
        ),
        (_, sarp_context::DatasetSource::Vg) => {
            let dir = sarp_world::DataDir::resolve(data_dir)?;
            sarp_context::ContextData::vg_from_dir(dir.path()).with_context(|| {
                format!(
                    "loading {}",
                    dir.path().join(sarp_context::VG_FILE).display()
                )
            })?
        }
        (None, sarp_context::DatasetSource::Views) => {
            let dir = sarp_world::DataDir::resolve(data_dir)?;
            let world = sarp_world::World::load(&dir).context("loading the floor plans")?;
            sarp_context::ContextData::Views(
                sarp_sim::training_dataset(&world, &sarp_sim::default_training())
                    .context("building D from the training floor plans")?,
            )
        }
    })
}
