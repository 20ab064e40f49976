//! `ros2-bridge`: ROS 2 robots (rmw_zenoh, Nav2, a 3-D detector) join a sarp fleet.

use anyhow::Context;
use clap::Parser;
use ros2_bridge::{BridgeSettings, BridgeWorld, RobotBinding};
use sarp_bus::ZenohArgs;
use std::path::PathBuf;
use std::sync::Arc;

#[derive(Debug, Parser)]
#[command(name = "ros2-bridge", version, about)]
struct Args {
    #[command(flatten)]
    zenoh: ZenohArgs,
    /// A robot: `ID=NAMESPACE` (`r1=/robot1`: sarp robot r1 is the ROS 2 robot whose topics
    /// are under /robot1). Repeatable.
    #[arg(long = "robot", value_name = "ID=NAMESPACE", required = true)]
    robots: Vec<String>,
    /// The floor plan or building bus name its tasks run in (ignored with --site).
    #[arg(long, default_value = "FloorPlan1")]
    scene: String,
    /// The site its tasks run in (the user's own building: `sarp site check F`).
    #[arg(long, value_name = "FILE")]
    site: Option<PathBuf>,
    /// The bridge's settings (JSON5): arrive_m, goal_timeout_s, dwell_s, detect_score,
    /// robot_lost_s, map_frame, base_frame, classes, site_in_map, domain.
    #[arg(long, value_name = "FILE")]
    settings: Option<PathBuf>,
    /// Do not publish the fleet's views for RViz (/sarp/scene_graph, /sarp/belief,
    /// /sarp/waypoints, /sarp/events).
    #[arg(long)]
    no_views: bool,
    /// Data directory; default `SARP_DATA_DIR` or ../shared/data.
    #[arg(long)]
    data_dir: Option<PathBuf>,
}

fn binding(arg: &str) -> anyhow::Result<RobotBinding> {
    let (id, ns) = arg
        .split_once('=')
        .with_context(|| format!("--robot {arg}: expected ID=NAMESPACE, e.g. r1=/robot1"))?;
    anyhow::ensure!(
        !id.is_empty() && !ns.trim_matches('/').is_empty(),
        "--robot {arg}: the id and the namespace must not be empty"
    );
    Ok(RobotBinding {
        id: id.into(),
        namespace: format!("/{}", ns.trim_matches('/')),
    })
}

#[tokio::main(flavor = "multi_thread")]
async fn main() -> anyhow::Result<()> {
    sarp_bus::service::init_tracing();
    let args = Args::parse();
    args.zenoh.to_config()?;
    let robots: Vec<RobotBinding> = args
        .robots
        .iter()
        .map(|r| binding(r))
        .collect::<anyhow::Result<_>>()?;
    let settings = match &args.settings {
        Some(p) => BridgeSettings::load(p)?,
        None => BridgeSettings::default(),
    };
    let dir = sarp_world::DataDir::resolve(args.data_dir.clone())?;
    let world = sarp_world::World::load(&dir)
        .context("loading the world")?
        .with_site_file(args.site.as_deref())?;
    let scene = match world.site() {
        Some((site, _)) => site.name().to_string(),
        None => args.scene.clone(),
    };
    let world = Arc::new(BridgeWorld::of(Arc::new(world)));
    let shutdown = sarp_bus::service::Shutdown::on_signals();
    let mut running = tokio::task::JoinSet::new();
    if !args.no_views {
        let views = args.zenoh.with_timestamping();
        let bus = sarp_bus::Bus::open(&views, "ros2-bridge.views").await?;
        let maps = Some(recorder::foxglove::map_source(world.world.clone()));
        let (domain, stop) = (settings.domain, shutdown.clone());
        running.spawn(async move {
            let ran = ros2_bridge::views::run(&bus, domain, maps, stop).await;
            (
                "views".to_owned(),
                ran.map_err(ros2_bridge::BridgeError::from),
            )
        });
    }
    for robot in robots {
        let bus = sarp_bus::Bus::open(&args.zenoh, &format!("ros2-bridge.{}", robot.id)).await?;
        let ctx = sarp_bus::service::ServiceContext::for_robot(
            bus,
            "ros2-bridge",
            &robot.id,
            shutdown.clone(),
        );
        let (world, scene, settings) = (world.clone(), scene.clone(), settings.clone());
        running.spawn(async move {
            let id = robot.id.clone();
            (
                id,
                ros2_bridge::run(ctx, &world, &scene, robot, settings).await,
            )
        });
    }
    let mut failed = None;
    while let Some(done) = running.join_next().await {
        match done {
            Ok((_, Ok(()))) => {}
            Ok((id, Err(e))) => {
                tracing::error!(robot = id, "stopped: {e:#}");
                failed.get_or_insert(anyhow::anyhow!("robot {id}: {e:#}"));
            }
            Err(e) => {
                failed.get_or_insert(anyhow::anyhow!("a bridge task panicked: {e}"));
            }
        }
    }
    failed.map_or(Ok(()), Err)
}
