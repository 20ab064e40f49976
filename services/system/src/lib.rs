//! The whole system in one process, for `sarp search`, the tests and the benches.
//!
//! Every service runs the code of its own binary. One session (the search's hub, a peer)
//! listens on a free loopback port; the base station's four services (perception relay, graph
//! fusion, inference, policy) run on the hub's own session (`Bus::share`: each its own sender
//! name and sequence numbers), so a message between two of them is handed over in the process;
//! the K simulated robots, the fleet monitor and the recorder each open a session of their own
//! and connect to the hub as its clients, as they would from other machines. No router, no
//! multicast scouting (see `peer_args`). Given `--connect` to a router instead, every service
//! opens its own session as a client of it, as in a deployment. The robots stand in one ALFRED
//! placement of the floor plan (or a building's rooms); one task is assigned; the recorder
//! (when asked) writes every message to MCAP.

use anyhow::{bail, Context};
use sarp_agent::{DetectorRates, ModelConfig, Planner, DEFAULT_POLICY_CACHE_CAP};
use sarp_bus::service::{Counters, ServiceContext, Shutdown};
use sarp_bus::{Bus, ZenohArgs};
use sarp_context::ContextData;
use sarp_wire::{Action, GraphSnapshot, Status, TargetObservation, TaskSpec};
use sarp_world::{DataDir, DetectorModel, World};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

/// What to search for, and how.
#[derive(Debug, Clone)]
pub struct SearchConfig {
    pub scene: String,
    /// `None`: a target drawn from the placement's valid targets.
    pub target: Option<String>,
    pub robots: usize,
    pub seed: u64,
    pub record: Option<PathBuf>,
    /// Also write the Foxglove topics into the recording (`recorder::RecorderOptions::foxglove`).
    pub foxglove: bool,
    pub data_dir: Option<PathBuf>,
    /// The common Zenoh arguments; the fleet and any extra endpoints or `--cfg` apply to every
    /// embedded session.
    pub zenoh: ZenohArgs,
    pub policy: policy::PolicySettings,
    /// Give up after this long.
    pub timeout: Duration,
    /// Fault injection: stop this robot (its session and liveliness token go away) once it
    /// has been given the command of this step, to show the task carrying on without it.
    pub drop_robot: Option<(String, u32)>,
    /// Fault injection: before the task, publish malformed perception input on the first
    /// robot's raw key (see [`MALFORMED_INPUTS`]); the relay must reject and count each one.
    pub inject_malformed: bool,
    /// Serve the Foxglove live view (`fleet_monitor::foxglove_ws`) on this listener, bound by
    /// the caller (so that it listens from the start, and the address is the caller's).
    pub foxglove_ws: Option<Arc<std::net::TcpListener>>,
    /// Every robot on the ROS 2 side: a simulated ROS 2 robot (`sim_robot::ros2`, goals in,
    /// poses and 3-D boxes out over rmw_zenoh's keys) with a `ros2-bridge` standing in for it,
    /// instead of a sarp `sim-robot`.
    pub ros2: Option<ros2_bridge::BridgeSettings>,
}

impl Default for SearchConfig {
    fn default() -> Self {
        Self {
            scene: "FloorPlan1".into(),
            target: None,
            robots: 1,
            seed: 1,
            record: None,
            foxglove: false,
            data_dir: None,
            zenoh: ZenohArgs {
                fleet: "default".into(),
                ..Default::default()
            },
            policy: policy::PolicySettings::default(),
            timeout: Duration::from_secs(120),
            drop_robot: None,
            inject_malformed: false,
            foxglove_ws: None,
            ros2: None,
        }
    }
}

/// One row of the paper's Table II: a robot's decision with what it was based on.
#[derive(Debug, Clone, Serialize)]
pub struct StepRow {
    pub step: u32,
    pub robot: String,
    /// Waypoint the robot was at when deciding.
    pub at: u32,
    /// Its last observation there.
    pub observation: String,
    pub biased: bool,
    /// `b'` over the waypoints.
    pub belief: Vec<f64>,
    pub action: String,
    /// Observation to this command (ms, by envelope stamps: one clock in one process), when
    /// the observation it was decided on is known.
    pub latency_ms: Option<f64>,
    /// The stamp of the observation it was decided on (ns since the Unix epoch), when known. A
    /// team's round waits for every robot's observation: the latest of a step's `observed_ns`
    /// is when the base station could start deciding that round.
    pub observed_ns: Option<u64>,
    /// The command's envelope stamp (ns since the Unix epoch).
    pub commanded_ns: u64,
}

/// The result of a search.
#[derive(Debug, Clone, Serialize)]
pub struct SearchReport {
    pub found: bool,
    pub reported_location: Option<u32>,
    pub true_location: Vec<u32>,
    pub total_cost: f64,
    pub steps: u32,
    pub robots: usize,
    pub messages_recorded: u64,
    pub target: String,
    pub scene: String,
    /// Index of the ALFRED placement the robots searched.
    pub placement: usize,
    pub reason: String,
    #[serde(skip)]
    pub rows: Vec<StepRow>,
    #[serde(skip)]
    pub graph: Option<GraphSnapshot>,
    #[serde(skip)]
    pub statuses: BTreeMap<String, Status>,
    #[serde(skip)]
    pub monitor_summary: serde_json::Value,
    /// Robots the policy announced as lost (`TaskEvent::RobotLost`).
    pub lost: Vec<String>,
}

/// What the embedded services share, each taking only its part: the world (robots, relay,
/// policy's maps), the planner (policy: measured rates, policy cache), the datasets `D`
/// (inference: Visual Genome's counts for the bias, the training views for the prior), and
/// the simulated detector (robots).
#[derive(Debug, Clone)]
pub struct SystemSetup {
    pub world: Arc<World>,
    pub planner: Arc<Planner>,
    pub datasets: inference::Datasets,
    pub detector: DetectorModel,
    pub model: ModelConfig,
}

/// Loads the world (holding the site file `site`, if given) and measures what the services
/// need on the training floor plans (the same training images the evaluation uses).
pub fn load_setup(
    data_dir: Option<PathBuf>,
    site: Option<&std::path::Path>,
) -> anyhow::Result<SystemSetup> {
    let dir = DataDir::resolve(data_dir)?;
    let world = World::load(&dir)
        .context("loading the floor plans and placements")?
        .with_site_file(site)?;
    let training = sarp_sim::default_training();
    let rates = sarp_sim::training_rates(&world, &training)
        .context("measuring the detector rates on the training floor plans")?;
    let bias = Arc::new(ContextData::vg_from_dir(dir.path()).with_context(|| {
        format!(
            "loading {}",
            dir.path().join(sarp_context::VG_FILE).display()
        )
    })?);
    let prior = match sarp_context::DEFAULT_PRIOR_DATASET {
        sarp_context::DatasetSource::Vg => bias.clone(),
        sarp_context::DatasetSource::Views => Arc::new(ContextData::Views(
            sarp_sim::training_dataset(&world, &training)
                .context("building D from the training floor plans' views")?,
        )),
    };
    let model = ModelConfig::default();
    let planner = Planner::new(DetectorRates::new(rates), model, DEFAULT_POLICY_CACHE_CAP)?;
    Ok(SystemSetup {
        world: Arc::new(world),
        planner: Arc::new(planner),
        datasets: inference::Datasets { bias, prior },
        detector: training.model,
        model,
    })
}

fn action_str(a: &Action) -> String {
    match a {
        Action::Go(j) => format!("go_{j}"),
        Action::Report(j) => format!("report_{j}"),
    }
}

fn obs_str(o: TargetObservation) -> &'static str {
    match o {
        TargetObservation::Detected => "Detected",
        TargetObservation::NotDetected => "NotDetected",
        TargetObservation::NotApplicable => "-",
    }
}

/// The Zenoh arguments of one embedded session. The hub (the search client's session, with
/// `listen`) is a peer; every other session (with `connect`) is a client of it, so the hub
/// routes every message and declaration: no router, no multicast scouting, no gossip mesh.
///
/// Why clients: with peers all round, each new peer gossips its way to a direct link with
/// every other, the others dial it back at the same moment, and the redundant link that Zenoh
/// closes leaves `open` waiting for start conditions that never come: it returns after the
/// scouting delay and warns "Scouting delay elapsed before start conditions are met" (eight
/// times in a 2-robot search). A client connects to its one endpoint and does not wait. And
/// through one hub, a liveliness token seen there proves that the declarations its session
/// made before it are routed, which is what the readiness wait relies on.
/// `--mode client` with `--connect`: the embedded sessions are all clients of the router(s)
/// named (the topology of a deployment, in one process), instead of clients of a hub.
pub fn via_router(zenoh: &ZenohArgs) -> bool {
    zenoh.mode == Some(sarp_bus::Mode::Client) && !zenoh.connect.is_empty()
}

fn peer_args(base: &ZenohArgs, listen: Vec<String>, connect: Vec<String>) -> ZenohArgs {
    let mut a = base.clone();
    a.mode.get_or_insert(if connect.is_empty() {
        sarp_bus::Mode::Peer
    } else {
        sarp_bus::Mode::Client
    });
    a.no_multicast_scouting = true;
    a.listen = listen
        .into_iter()
        .chain(base.listen.iter().cloned())
        .collect();
    a.connect = connect
        .into_iter()
        .chain(base.connect.iter().cloned())
        .collect();
    a
}

struct Running {
    name: String,
    counters: Arc<Counters>,
    handle: tokio::task::JoinHandle<anyhow::Result<()>>,
}

/// How long start-up may take: every service and robot up, subscribers matched.
pub const READY_TIMEOUT: Duration = Duration::from_secs(20);
/// How long [`drive_task`] waits after a task's end for the observations its last commands
/// were decided on.
pub const END_GRACE: Duration = Duration::from_millis(500);
/// How long [`drive_task`] hears nothing of a task before it sends the assignment again (the
/// policy sends a late command again every 2 s, and waits at most 3 s for fusion and 5 s for
/// inference in a round, so a running task is heard more often).
pub const TASK_QUIET: Duration = Duration::from_secs(10);

/// How long the end may take: every service stopped and its last messages delivered.
pub const SHUTDOWN_TIMEOUT: Duration = Duration::from_secs(5);

/// The liveliness tokens one session has seen go away, from the moment it is declared.
struct Departures(
    sarp_bus::LivelinessSubscriber,
    std::collections::BTreeSet<String>,
);

impl Departures {
    async fn watch(bus: &Bus, pattern: &str) -> anyhow::Result<Self> {
        Ok(Self(
            bus.subscribe_liveliness(pattern, false).await?,
            Default::default(),
        ))
    }

    /// Waits until every one of `keys` has gone (or `timeout` passes: a warning then, since
    /// `who` may miss the last messages of those left).
    async fn wait_gone(mut self, keys: &[String], timeout: Duration, who: &str) {
        let gone = async {
            while keys.iter().any(|k| !self.1.contains(k)) {
                match self.0.recv().await {
                    Ok(change) if !change.alive => {
                        self.1.insert(change.key);
                    }
                    Ok(_) => {}
                    Err(_) => break,
                }
            }
        };
        if tokio::time::timeout(timeout, gone).await.is_err() {
            let left: Vec<&String> = keys.iter().filter(|k| !self.1.contains(*k)).collect();
            tracing::warn!(
                ?left,
                "{who} did not see every service stop within {timeout:?}"
            );
        }
    }
}

/// Resolves with the name of the first embedded process that has stopped (never, while all
/// run): start-up gives up on it instead of waiting out [`READY_TIMEOUT`].
async fn first_stopped(running: &[Running]) -> String {
    loop {
        if let Some(r) = running.iter().find(|r| r.handle.is_finished()) {
            return r.name.clone();
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Waits up to [`SHUTDOWN_TIMEOUT`] for each process (whose shutdown was triggered) to end,
/// logs each that ended badly, and returns the first such failure, named after its process.
async fn join_all(running: Vec<Running>) -> Option<anyhow::Error> {
    let mut failure = None;
    for r in running {
        let result = match tokio::time::timeout(SHUTDOWN_TIMEOUT, r.handle).await {
            Ok(Ok(result)) => result,
            Ok(Err(e)) => Err(anyhow::anyhow!("panicked: {e}")),
            Err(_) => Err(anyhow::anyhow!("did not stop in time")),
        };
        if let Err(e) = result {
            tracing::warn!("{}: {e:#}", r.name);
            failure.get_or_insert(e.context(r.name));
        }
    }
    failure
}

pub use sarp_sim::{PlannedTask, MALFORMED_INPUTS};

mod driver;
mod search;
pub use driver::{drive_task, TaskRun};
pub use search::run_search;

/// The task `sarp search --seed S` runs, whether the robots are embedded or separate processes
/// (`sim-robot --seed S` stands in the same placement): `sarp_sim::plan_task`, or on a
/// building's bus name (`building:<rooms>:<seed>`) `sarp_sim::plan_building_task` on the
/// building `Building::make` rebuilds from it.
pub fn plan_task(
    setup: &SystemSetup,
    scene: &str,
    target: Option<&str>,
    robots: usize,
    seed: u64,
) -> anyhow::Result<PlannedTask> {
    let scene = sarp_world::TaskScene::resolve(&setup.world, scene)?;
    Ok(sarp_sim::plan_scene_task(
        &setup.world,
        &scene,
        target,
        robots,
        seed,
    )?)
}

/// Robot `robot` of a planned task as a simulated robot: `sim_robot::run(ctx, sim, settings)`
/// with the task's own scene (a building's bus name as [`plan_task`] writes it) and placement,
/// so that the robots of `sarp search` and of a test against a deployment see one world.
pub fn sim_robot_of(
    setup: &SystemSetup,
    planned: &PlannedTask,
    robot: &str,
) -> (sim_robot::SimWorld, sim_robot::SimRobotSettings) {
    let settings = sim_robot::SimRobotSettings {
        robot_id: robot.to_owned(),
        floor_plan: planned.spec.scene.clone(),
        placement: planned.placement,
        placements: planned.placements.clone(),
        move_ms: 0,
    };
    let sim = sim_robot::SimWorld {
        world: setup.world.clone(),
        detector: setup.detector.clone(),
        model: setup.model,
    };
    (sim, settings)
}

/// The bus name of the building in `file` (`building:<rooms>:<seed>`), once checked that the
/// services can rebuild it: `Building::make` with the file's room count and seed gives the
/// file's building exactly (a hand-edited building cannot be sent on the bus yet).
pub fn building_scene(world: &World, file: &std::path::Path) -> anyhow::Result<String> {
    let building = sarp_world::Building::load(file)?;
    let name = building
        .bus_name(world)
        .with_context(|| format!("{}", file.display()))?;
    Ok(name.to_string())
}

/// The tasks of one round of the soak (`tests/soak.rs`, `sarp bench soak`): `tasks` tasks of
/// `robots_per_task` robots each (`r1`, `r2`, ... in task order) in one placement of FloorPlan1,
/// each for another object of it, from start waypoints spread round the room, all varying
/// with `round`.
pub fn soak_tasks(
    setup: &SystemSetup,
    round: usize,
    tasks: usize,
    robots_per_task: usize,
) -> anyhow::Result<Vec<TaskSpec>> {
    let planned = plan_task(setup, "FloorPlan1", None, robots_per_task, 1)?;
    let trial = setup
        .world
        .trials("FloorPlan1")
        .nth(planned.placement)
        .context("FloorPlan1 has no such placement")?;
    let scene = setup.world.scene_of(trial)?;
    let mut labels: Vec<String> = scene
        .targets()
        .map(|e| scene.entities[e].label.clone())
        .collect();
    labels.sort();
    labels.dedup();
    anyhow::ensure!(!labels.is_empty(), "the placement has no targets");
    let n = setup.world.waypoints("FloorPlan1")?.len();
    Ok((0..tasks)
        .map(|t| TaskSpec {
            task_id: format!("soak-{round}-{t}"),
            scene: "FloorPlan1".into(),
            target: labels[(t + round) % labels.len()].clone(),
            robots: (0..robots_per_task)
                .map(|i| format!("r{}", t * robots_per_task + i + 1))
                .collect(),
            start_waypoints: (0..robots_per_task)
                .map(|i| ((t + round + i * n / robots_per_task) % n) as u32)
                .collect(),
            seed: (round * 100 + t) as u64,
        })
        .collect())
}

/// What each of the base station's services is started with (their `--service-config`
/// settings when they run as processes of their own).
#[derive(Debug, Clone, Default)]
pub struct BaseStationSettings {
    pub fusion: graph_fusion::FusionSettings,
    pub inference: inference::InferenceSettings,
    pub policy: policy::PolicySettings,
}

/// The base station's four services' contexts, in the order they start.
struct BaseContexts {
    relay: ServiceContext,
    fusion: ServiceContext,
    inference: ServiceContext,
    policy: ServiceContext,
}

/// Starts the perception relay, graph fusion, inference and the policy on their contexts, in
/// that order (each declares its token after its subscriptions; those started later find the
/// earlier ones' queryables up).
fn spawn_base_station(
    c: BaseContexts,
    setup: &SystemSetup,
    settings: BaseStationSettings,
) -> Vec<Running> {
    let BaseStationSettings {
        fusion,
        inference: inference_settings,
        policy: policy_settings,
    } = settings;
    let labels = setup.world.layouts().labels();
    let datasets = setup.datasets.clone();
    let maps = policy::Maps {
        world: setup.world.clone(),
        planner: setup.planner.clone(),
    };
    let entry = |ctx: &ServiceContext| (ctx.service.clone(), ctx.counters.clone());
    let entries = [
        entry(&c.relay),
        entry(&c.fusion),
        entry(&c.inference),
        entry(&c.policy),
    ];
    let (relay, fuse, infer, decide) = (c.relay, c.fusion, c.inference, c.policy);
    let handles: [tokio::task::JoinHandle<anyhow::Result<()>>; 4] = [
        tokio::spawn(async move { Ok(perception_relay::run(relay, labels).await?) }),
        tokio::spawn(async move {
            graph_fusion::run(fuse, fusion).await?;
            Ok(())
        }),
        tokio::spawn(async move { Ok(inference::run(infer, datasets, inference_settings).await?) }),
        tokio::spawn(async move { Ok(policy::run(decide, maps, policy_settings).await?) }),
    ];
    entries
        .into_iter()
        .zip(handles)
        .map(|((name, counters), handle)| Running {
            name,
            counters,
            handle,
        })
        .collect()
}

/// Runs the base station (perception relay, graph fusion, inference, policy) in this process
/// on one Zenoh session opened from `zenoh` (`sarp base-station`): the deployment's
/// alternative to four processes of their own. Between them a message is handed over in the
/// process; from a robot it crosses the links to this session once (through a router: robot
/// to router to here). Runs until `stop` fires (the command line's: SIGINT or SIGTERM), or
/// until a service stops, whose error it returns (the others are stopped first).
pub async fn run_base_station(
    zenoh: &ZenohArgs,
    setup: Arc<SystemSetup>,
    settings: BaseStationSettings,
    stop: Shutdown,
) -> anyhow::Result<()> {
    let bus = Bus::open(zenoh, "base-station").await?;
    let (trigger, shutdown) = Shutdown::new();
    {
        let trigger = trigger.clone();
        tokio::spawn(async move {
            stop.wait().await;
            trigger.trigger();
        });
    }
    let context = |name: &str| -> anyhow::Result<ServiceContext> {
        let handle = bus.share(&format!("{name}.0"))?;
        Ok(ServiceContext::new(handle, name, "0", shutdown.clone()))
    };
    let contexts = BaseContexts {
        relay: context("perception-relay")?,
        fusion: context("graph-fusion")?,
        inference: context("inference")?,
        policy: context("policy")?,
    };
    let running = spawn_base_station(contexts, &setup, settings);
    tracing::info!("base station started: perception-relay, graph-fusion, inference, policy");
    let stopped = tokio::select! {
        _ = shutdown.wait() => None,
        name = first_stopped(&running) => Some(name),
    };
    if let Some(name) = &stopped {
        tracing::error!("{name} stopped: stopping the base station");
    }
    trigger.trigger();
    let failure = join_all(running).await;
    bus.close().await;
    match (failure, stopped) {
        (Some(e), _) => Err(e),
        (None, Some(name)) => bail!("{name} stopped"),
        (None, None) => Ok(()),
    }
}
