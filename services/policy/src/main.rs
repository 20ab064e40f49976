//! `policy`: solved POMDP policies and shared beliefs driving the robots of each task.

use anyhow::Context;
use clap::Parser;
use sarp_bus::service::ServiceArgs;
use std::path::PathBuf;
use std::sync::Arc;

#[derive(Debug, Parser)]
#[command(name = "policy", version, about)]
struct Args {
    #[command(flatten)]
    service: ServiceArgs,
    /// Data directory; default `SARP_DATA_DIR` or ../shared/data.
    #[arg(long)]
    data_dir: Option<PathBuf>,
    /// Solved policies kept in memory (least recently used ones are dropped).
    #[arg(long, default_value_t = sarp_agent::DEFAULT_POLICY_CACHE_CAP)]
    policy_cache: usize,
    /// Keep a journal of every running task in DIR (one JSON-lines file per task, removed when
    /// it ends): restarted, also after `kill -9`, the policy picks those tasks up again.
    #[arg(long, value_name = "DIR")]
    state_dir: Option<PathBuf>,
    /// The site it plans on (`sarp site check F` validates one): tasks for it name it by its
    /// hash (`site:<hash>`); tasks for another site are refused by name.
    #[arg(long, value_name = "FILE")]
    site: Option<PathBuf>,
}

#[tokio::main(flavor = "multi_thread")]
async fn main() -> anyhow::Result<()> {
    sarp_bus::service::init_tracing();
    let args = Args::parse();
    let mut settings: policy::PolicySettings = args.service.settings()?;
    if args.state_dir.is_some() {
        settings.state_dir = args.state_dir.clone();
    }
    settings.method()?;
    settings.coordination()?;
    settings.first_look()?;
    settings.turn_order()?;
    // A mistake in the arguments is reported before anything is loaded.
    args.service.zenoh.to_config()?;
    // The policy needs the maps and the detector rates measured on the training floor plans.
    let dir = sarp_world::DataDir::resolve(args.data_dir.clone())?;
    let world = sarp_world::World::load(&dir)
        .context("loading the floor plans")?
        .with_site_file(args.site.as_deref())?;
    if let Some((site, _)) = world.site() {
        tracing::info!(site = %site.name(), title = %site.title, "holding a site");
    }
    let training = sarp_sim::default_training();
    let rates = sarp_sim::training_rates(&world, &training)
        .context("measuring the detector rates on the training floor plans")?;
    let planner = sarp_agent::Planner::new(
        sarp_agent::DetectorRates::new(rates),
        sarp_agent::ModelConfig::default(),
        args.policy_cache,
    )?;
    let maps = policy::Maps {
        world: Arc::new(world),
        planner: Arc::new(planner),
    };
    let ctx = args.service.open("policy").await?;
    policy::run(ctx, maps, settings).await?;
    Ok(())
}
