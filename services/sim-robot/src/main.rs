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
    /// Speak only ROS 2 (as a Nav2 robot under rmw_zenoh): goals on /<id>/goal_pose, poses on
    /// /<id>/amcl_pose, the simulated detector's boxes on /<id>/detections; a ros2-bridge
    /// stands in for it on the sarp side. Needs --seed: the robot stands in the task
    /// `sarp task --robots K --seed SEED` assigns (K the robots given here).
    #[arg(long, requires = "seed")]
    ros2: bool,
    /// With --ros2: driving speed (m/s).
    #[arg(long, default_value_t = 5.0, requires = "ros2")]
    speed: f64,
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
    anyhow::ensure!(
        args.speed.is_finite() && args.speed > 0.0,
        "--speed {}: expected a positive number of m/s",
        args.speed
    );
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
    let named = sarp_world::TaskScene::resolve(&world, &scene)?;
    // As tasks name it (`building:4:07` is `building:4:7`; a site by its hash).
    let scene = named.name();
    let task_scene = named.simulated(&world)?;
    let placements = placements(&args, &world, &task_scene)?;
    // The task `sarp task --seed` assigns, for a ROS 2 robot's images (its target and seed).
    let planned = match (args.ros2, args.seed) {
        (true, Some(seed)) => Some(sarp_sim::plan_scene_task(
            &world,
            &named,
            args.target.as_deref(),
            args.robot.len(),
            seed,
        )?),
        _ => None,
    };
    let sim = sim_robot::SimWorld {
        world: Arc::new(world),
        detector: sarp_sim::default_training().model,
        model: sarp_agent::ModelConfig::default(),
    };
    let shutdown = sarp_bus::service::Shutdown::on_signals();
    if let Some(planned) = planned {
        return run_ros2_robots(&args, sim, &scene, &planned, shutdown).await;
    }
    run_sim_robots(&args, sim, &scene, placements, shutdown).await
}

/// Where each room's objects are: the placement `--seed` draws (as `sarp task --seed` does),
/// else `--placement` (0 by default) in every room.
fn placements(
    args: &Args,
    world: &sarp_world::World,
    task_scene: &sarp_world::TaskScene<'_>,
) -> anyhow::Result<Vec<usize>> {
    let draw = sarp_sim::TrialDraw {
        target: args.target.as_deref(),
    };
    Ok(match task_scene {
        sarp_world::TaskScene::Building { building, map, .. } => {
            match (args.placement, args.seed) {
                (_, Some(seed)) => {
                    sarp_sim::sample_building_trial(world, building, map, draw, seed, 0)?.placements
                }
                (p, None) => vec![p.unwrap_or(0); building.rooms.len()],
            }
        }
        sarp_world::TaskScene::FloorPlan { name, .. } => vec![match (args.placement, args.seed) {
            (Some(p), _) => p,
            (None, Some(seed)) => sarp_sim::sample_trial(world, name, draw, seed, 0)?.placement,
            (None, None) => 0,
        }],
        sarp_world::TaskScene::Site { name, .. } => {
            anyhow::bail!(
                "site {name}: a simulated robot needs a site made from a floor plan or building"
            )
        }
    })
}

/// Every robot as a sarp simulated robot, in `placements`.
async fn run_sim_robots(
    args: &Args,
    sim: sim_robot::SimWorld,
    scene: &str,
    placements: Vec<usize>,
    shutdown: sarp_bus::service::Shutdown,
) -> anyhow::Result<()> {
    let mut robots = tokio::task::JoinSet::new();
    for id in &args.robot {
        let bus = sarp_bus::Bus::open(&args.zenoh, &format!("sim-robot.{id}")).await?;
        let ctx =
            sarp_bus::service::ServiceContext::for_robot(bus, "sim-robot", id, shutdown.clone());
        let settings = sim_robot::SimRobotSettings {
            robot_id: id.clone(),
            floor_plan: scene.to_owned(),
            placement: placements[0],
            placements: placements.clone(),
            move_ms: args.move_ms,
        };
        let sim = sim.clone();
        let id = id.clone();
        robots.spawn(async move { (id, sim_robot::run(ctx, sim, settings).await) });
    }
    join(robots).await
}

/// `--ros2`: every robot as a simulated ROS 2 robot in the planned task.
async fn run_ros2_robots(
    args: &Args,
    sim: sim_robot::SimWorld,
    scene: &str,
    planned: &sarp_sim::PlannedTask,
    shutdown: sarp_bus::service::Shutdown,
) -> anyhow::Result<()> {
    let mut robots = tokio::task::JoinSet::new();
    for id in &args.robot {
        anyhow::ensure!(
            planned.spec.robots.contains(id),
            "--robot {id}: the task of --seed names robots {:?}",
            planned.spec.robots
        );
        let bus = sarp_bus::Bus::open(&args.zenoh, &format!("sim-nav.{id}")).await?;
        let settings = sim_robot::SimRobotSettings {
            robot_id: id.clone(),
            floor_plan: scene.to_owned(),
            placement: planned.placement,
            placements: planned.placements.clone(),
            move_ms: 0,
        };
        let mut ros = sim_robot::ros2::Ros2SimSettings::new(id, &format!("/{id}"));
        ros.speed_mps = args.speed;
        let (sim, spec, stop, id) = (
            sim.clone(),
            planned.spec.clone(),
            shutdown.clone(),
            id.clone(),
        );
        robots.spawn(async move {
            let ran = sim_robot::run_ros2(&bus, sim, settings, ros, spec, stop).await;
            (id, ran)
        });
    }
    join(robots).await
}

/// Waits for every robot; the first that failed is the error.
async fn join(
    mut robots: tokio::task::JoinSet<(String, Result<(), sim_robot::SimRobotError>)>,
) -> anyhow::Result<()> {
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
