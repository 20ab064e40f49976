//! `sim-robot`: a simulated robot in an AI2-THOR floor plan.

use anyhow::Context;
use clap::Parser;
use sarp_bus::ZenohArgs;
use std::path::PathBuf;
use std::sync::Arc;

#[derive(Debug, Parser)]
#[command(name = "sim-robot", version, about)]
struct Args {
    #[command(flatten)]
    zenoh: ZenohArgs,
    /// The robot's id (a key chunk). Repeatable: several robots in one process (a simulated
    /// fleet, e.g. for soak tests), each with its own Zenoh session, sharing one world.
    #[arg(long, default_value = "r1")]
    robot: Vec<String>,
    /// The floor plan it stands in, or a building's bus name `building:<rooms>:<seed>` (the
    /// building `sarp building make --rooms R --seed S` makes).
    #[arg(long, default_value = "FloorPlan1")]
    scene: String,
    /// The building file it stands in (made by `sarp building make`; it must be what `make`
    /// gives for its room count and seed: the services rebuild it from those).
    #[arg(long, conflicts_with = "scene", value_name = "FILE")]
    building: Option<PathBuf>,
    /// The site file it stands in: one made by `sarp site from` (a simulated robot moves in the
    /// floor plan or building the site was made from; tasks name the site).
    #[arg(long, conflicts_with_all = ["scene", "building"], value_name = "FILE")]
    site: Option<PathBuf>,
    /// Index of the ALFRED placement among the floor plan's trials (default 0; on a building,
    /// every room's placement 0).
    #[arg(long, conflicts_with = "seed")]
    placement: Option<usize>,
    /// Stand in the placement that `sarp search --seed SEED` (and `sarp task --seed SEED`)
    /// draws, so a deployment's search is the embedded one.
    #[arg(long)]
    seed: Option<u64>,
    /// With `--seed`: the target type `sarp task --target` names (it narrows the draw).
    #[arg(long, requires = "seed")]
    target: Option<String>,
    /// How long each move takes (ms), as on a real robot: a command is answered this long
    /// after it came (default 0: at once).
    #[arg(long, default_value_t = 0)]
    move_ms: u64,
    /// Data directory; default `SARP_DATA_DIR` or ../shared/data.
    #[arg(long)]
    data_dir: Option<PathBuf>,
}

#[tokio::main(flavor = "multi_thread")]
async fn main() -> anyhow::Result<()> {
    sarp_bus::service::init_tracing();
    let args = Args::parse();
    // A mistake in the arguments is reported before anything is loaded.
    args.zenoh.to_config()?;
    // A simulated robot needs the world only: no detector rates, no dataset.
    let dir = sarp_world::DataDir::resolve(args.data_dir.clone())?;
    let mut world = sarp_world::World::load(&dir).context("loading the world")?;
    let scene = match (&args.building, &args.site) {
        (Some(file), _) => {
            let b = sarp_world::Building::load(file)?;
            b.bus_name(&world)
                .with_context(|| format!("{}", file.display()))?
                .to_string()
        }
        (None, Some(file)) => {
            let site = sarp_world::Site::load(file)?;
            let name = site.name().to_string();
            world = world.with_site(site)?;
            name
        }
        (None, None) => args.scene.clone(),
    };
    let draw = sarp_sim::TrialDraw {
        target: args.target.as_deref(),
    };
    let named = sarp_world::TaskScene::resolve(&world, &scene)?;
    // As tasks name it (`building:4:07` is `building:4:7`; a site by its hash).
    let scene = named.name();
    let task_scene = named.simulated(&world)?;
    let placements = match &task_scene {
        sarp_world::TaskScene::Building { building, map, .. } => {
            match (args.placement, args.seed) {
                (_, Some(seed)) => {
                    sarp_sim::sample_building_trial(&world, building, map, draw, seed, 0)?
                        .placements
                }
                (p, None) => vec![p.unwrap_or(0); building.rooms.len()],
            }
        }
        sarp_world::TaskScene::FloorPlan { name, .. } => vec![match (args.placement, args.seed) {
            (Some(p), _) => p,
            (None, Some(seed)) => sarp_sim::sample_trial(&world, name, draw, seed, 0)?.placement,
            (None, None) => 0,
        }],
        sarp_world::TaskScene::Site { name, .. } => {
            anyhow::bail!(
                "site {name}: a simulated robot needs a site made from a floor plan or building"
            )
        }
    };
    let placement = placements[0];
    let sim = sim_robot::SimWorld {
        world: Arc::new(world),
        detector: sarp_sim::default_training().model,
        model: sarp_agent::ModelConfig::default(),
    };
    let shutdown = sarp_bus::service::Shutdown::on_signals();
    let mut robots = tokio::task::JoinSet::new();
    for id in &args.robot {
        let bus = sarp_bus::Bus::open(&args.zenoh, &format!("sim-robot.{id}")).await?;
        let ctx =
            sarp_bus::service::ServiceContext::for_robot(bus, "sim-robot", id, shutdown.clone());
        let settings = sim_robot::SimRobotSettings {
            robot_id: id.clone(),
            floor_plan: scene.clone(),
            placement,
            placements: placements.clone(),
            move_ms: args.move_ms,
        };
        let sim = sim.clone();
        let id = id.clone();
        robots.spawn(async move { (id, sim_robot::run(ctx, sim, settings).await) });
    }
    let mut failed = None;
    while let Some(done) = robots.join_next().await {
        match done {
            Ok((_, Ok(()))) => {}
            Ok((id, Err(e))) => {
                tracing::error!(robot = id, "stopped: {e:#}");
                failed.get_or_insert(anyhow::anyhow!("robot {id}: {e:#}"));
            }
            Err(e) => {
                failed.get_or_insert(anyhow::anyhow!("a robot task panicked: {e}"));
            }
        }
    }
    failed.map_or(Ok(()), Err)
}
