//! The whole system in one process, for `sarp search`, the tests and the benches.
//!
//! Every service runs as in its own binary, with its own Zenoh session: one session (the
//! search client's, a peer) listens on a free loopback port, every other connects to it as its
//! client; no router, no multicast scouting (see `peer_args`). K simulated robots stand in one
//! ALFRED placement of the floor plan; one task is assigned; the recorder (when asked) writes
//! every message to MCAP.

use anyhow::{bail, Context};
use recorder::{Recorder, RecorderOptions};
use sarp_agent::{DetectorRates, ModelConfig, Planner, DEFAULT_POLICY_CACHE_CAP};
use sarp_bus::service::{Counters, ServiceContext, Shutdown};
use sarp_bus::{Bus, ZenohArgs};
use sarp_context::ContextData;
use sarp_wire::{
    Action, Command, GraphSnapshot, Observation, Status, TargetObservation, TaskEvent, TaskOutcome,
    TaskSpec,
};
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

/// Loads the world and measures what the services need on the training floor plans (the
/// same training images the evaluation uses).
pub fn load_setup(data_dir: Option<PathBuf>) -> anyhow::Result<SystemSetup> {
    let dir = DataDir::resolve(data_dir)?;
    let world = World::load(&dir).context("loading the floor plans and placements")?;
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
    if sarp_world::BuildingName::is_building(scene) {
        let building = sarp_world::BuildingName::parse(scene)?.make(&setup.world)?;
        let map = building.map(&setup.world)?;
        return Ok(sarp_sim::plan_building_task(
            &setup.world,
            &building,
            &map,
            target,
            robots,
            seed,
        )?);
    }
    Ok(sarp_sim::plan_task(
        &setup.world,
        scene,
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

/// What one task did, as seen on the bus.
#[derive(Debug, Clone)]
pub struct TaskRun {
    pub outcome: TaskOutcome,
    pub rows: Vec<StepRow>,
    pub lost: Vec<String>,
}

/// Assigns `spec` on the bus and follows it to its end: every command becomes a [`StepRow`]
/// (`on_row`), and `failed` is asked after each message whether a process it watches has
/// stopped (its name ends the task with an error). The services and robots must be up.
pub async fn drive_task(
    hub: &Bus,
    spec: &TaskSpec,
    timeout: Duration,
    mut on_row: impl FnMut(&StepRow),
    failed: impl Fn() -> Option<String>,
) -> anyhow::Result<TaskRun> {
    let keys = hub.keys().clone();
    let task_id = spec.task_id.clone();
    let events = hub.subscribe::<TaskEvent>(&keys.tasks()).await?;
    let commands = hub.subscribe::<Command>(&keys.command_any()).await?;
    let observations = hub
        .subscribe::<Observation>(&keys.observation_any())
        .await?;
    // Our subscriptions are declared; they travel to every peer (or the router) ahead of the
    // assignment, so the policy knows them before it hears of the task. The assignment itself
    // must reach a remote subscriber (the policy, whose token the caller waited for).
    hub.wait_for_subscribers(&keys.tasks(), READY_TIMEOUT.min(timeout))
        .await?;
    // A policy that comes up after the assignment went out (it was down, restarting) never
    // heard of the task, and the end of a task published while the router was down never
    // comes: the assignment is sent again whenever a policy's token appears (a policy, or
    // this client, reconnected), and when nothing of the task has been heard for
    // `TASK_QUIET` (a running task's policy sends a late command again every 2 s). The policy
    // starts a task once and answers a repeated assignment of a task that ended with its end
    // again; a robot answers a repeated assignment before any command with its first
    // observation again. An undisturbed task sends it once.
    let policies = hub
        .subscribe_liveliness(&keys.service_alive("policy", "*"), false)
        .await?;
    hub.put(&keys.tasks(), TaskEvent::Assigned(spec.clone()))
        .await?;

    // Per (robot, step): the observation's stamp, waypoint and outcome. A command of step k is
    // decided on the robot's observation of step k - 1; the two come from different sessions
    // and may arrive in either order, so a command waits here until that observation is in.
    let mut seen: BTreeMap<(String, u32), (u64, u32, TargetObservation)> = BTreeMap::new();
    let mut pending: Vec<(Command, u64)> = Vec::new();
    let mut commanded: std::collections::BTreeSet<(String, u32)> = Default::default();
    let mut rows = Vec::new();
    let mut lost = Vec::new();
    let mut emit = |c: &Command, stamp: u64, before: Option<(u64, u32, TargetObservation)>| {
        let latency_ms = before.map(|(t, _, _)| stamp.saturating_sub(t) as f64 / 1e6);
        let (at, z) = before.map_or((0, TargetObservation::NotApplicable), |(_, at, z)| (at, z));
        let row = StepRow {
            step: c.step,
            robot: c.robot_id.clone(),
            at,
            // Step 1's is the robot's first image where it starts (the policy uses it unless
            // its `first_look` is `skip`).
            observation: if before.is_some() {
                obs_str(z).into()
            } else {
                "-".into()
            },
            biased: c.biased,
            belief: c.belief.clone(),
            action: action_str(&c.action),
            latency_ms,
            observed_ns: before.map(|(t, _, _)| t),
            commanded_ns: stamp,
        };
        on_row(&row);
        rows.push(row);
    };
    let deadline = tokio::time::Instant::now() + timeout;
    let mut heard = tokio::time::Instant::now();
    let outcome: TaskOutcome = loop {
        tokio::select! {
            biased;
            o = observations.recv() => {
                if let Some(r) = readable(o?) {
                    if record_observation(&mut seen, &task_id, r) {
                        heard = tokio::time::Instant::now();
                    }
                }
            }
            c = commands.recv() => {
                if let Some(r) = readable(c?) {
                    // A command sent again (its observation was late) is one decision: one row.
                    let c = r.envelope.body;
                    if c.task_id == task_id {
                        heard = tokio::time::Instant::now();
                        if commanded.insert((c.robot_id.clone(), c.step)) {
                            pending.push((c, r.envelope.stamp_ns));
                        }
                    }
                }
            }
            e = events.recv() => {
                if let Some(r) = readable(e?) {
                    // One key carries every task's events.
                    match r.envelope.body {
                        TaskEvent::Ended(o) if o.task_id == task_id => break o,
                        TaskEvent::RobotLost { task_id: t, robot_id } if t == task_id => lost.push(robot_id),
                        _ => {}
                    }
                }
            }
            p = policies.recv() => {
                if p?.alive {
                    hub.put(&keys.tasks(), TaskEvent::Assigned(spec.clone())).await?;
                }
            }
            _ = tokio::time::sleep_until(heard + TASK_QUIET) => {
                heard = tokio::time::Instant::now();
                hub.put(&keys.tasks(), TaskEvent::Assigned(spec.clone())).await?;
            }
            _ = tokio::time::sleep_until(deadline) => bail!("the search did not end within {timeout:?}"),
        }
        pending.retain(|(c, stamp)| match seen.get(&decided_on(c)).copied() {
            Some(before) => {
                emit(c, *stamp, Some(before));
                false
            }
            None => true,
        });
        if let Some(failed) = failed() {
            bail!("{failed} stopped during the search");
        }
    };
    // The policy published every command before the end, but the observation a last command
    // was decided on may come after it: the policy can hear it first and end the task before
    // it reaches us (in the embedded search it shares the hub's session, where its end is
    // handed over at once). Wait a little for those; one still missing (a robot lost) leaves
    // its row without a position.
    let grace = tokio::time::Instant::now() + END_GRACE;
    let missing = |pending: &[(Command, u64)], seen: &BTreeMap<_, _>| {
        pending
            .iter()
            .any(|(c, _)| !seen.contains_key(&decided_on(c)))
    };
    while missing(&pending, &seen) {
        let Ok(o) = tokio::time::timeout_at(grace, observations.recv()).await else {
            break;
        };
        if let Some(r) = readable(o?) {
            record_observation(&mut seen, &task_id, r);
        }
    }
    for (c, stamp) in std::mem::take(&mut pending) {
        let before = seen.get(&decided_on(&c)).copied();
        emit(&c, stamp, before);
    }

    Ok(TaskRun {
        outcome,
        rows,
        lost,
    })
}

/// A received message, or `None` (logged) when its payload did not decode: the task goes on
/// without it, and the log says what was passed over.
fn readable<B>(
    r: Result<sarp_bus::bus::Received<B>, sarp_wire::codec::DecodeError>,
) -> Option<sarp_bus::bus::Received<B>> {
    r.map_err(|e| tracing::warn!("a message the task's driver cannot read: {e}"))
        .ok()
}

/// The (robot, step) of the observation command `c` was decided on.
fn decided_on(c: &Command) -> (String, u32) {
    (c.robot_id.clone(), c.step.saturating_sub(1))
}

/// Keeps the first observation of each (robot, step) of task `task_id`, by its stamp, waypoint
/// and outcome; whether the observation was of that task.
fn record_observation(
    seen: &mut BTreeMap<(String, u32), (u64, u32, TargetObservation)>,
    task_id: &str,
    r: sarp_bus::bus::Received<Observation>,
) -> bool {
    let o = r.envelope.body;
    if o.task_id != task_id {
        return false;
    }
    seen.entry((o.robot_id, o.step))
        .or_insert((r.envelope.stamp_ns, o.waypoint, o.observation));
    true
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

/// Runs one search with every service embedded. `on_row` sees each decision as it is made.
pub async fn run_search(
    config: &SearchConfig,
    setup: Arc<SystemSetup>,
    mut on_row: impl FnMut(&StepRow),
) -> anyhow::Result<SearchReport> {
    let planned = plan_task(
        &setup,
        &config.scene,
        config.target.as_deref(),
        config.robots,
        config.seed,
    )?;
    let robots = planned.spec.robots.clone();
    // Embedded, the base station's services (relay, fusion, inference, policy) share the
    // hub's session, as services in one process should: a message between two of them is
    // handed over in the process, and a robot's observation crosses one link to reach them
    // (each of the four hops of a detection round crossed two, client to hub to client).
    // Through a router every session is a client, as in a deployment.
    let share_hub = !via_router(&config.zenoh);
    let (hub, client_args) = if !share_hub {
        // Every session a client of the given router(s), as in a deployment.
        let mut a = config.zenoh.clone();
        a.no_multicast_scouting = true;
        (Bus::open(&a, "sarp-search").await?, a)
    } else {
        let (hub, endpoint) = Bus::open_on_a_free_port("sarp-search", |endpoint| {
            peer_args(&config.zenoh, vec![endpoint.to_owned()], vec![])
        })
        .await?;
        (hub, peer_args(&config.zenoh, vec![], vec![endpoint]))
    };
    let keys = hub.keys().clone();
    let connect = || client_args.clone();
    let (trigger, shutdown) = Shutdown::new();
    let recorder = match &config.record {
        Some(path) => {
            let bus = Bus::open(&connect(), "recorder").await?;
            let mut opts = RecorderOptions::new(path);
            opts.keys = vec![keys.all(), keys.alive_all()];
            if config.foxglove {
                opts.foxglove = Some(recorder::FoxgloveOptions {
                    world: Some(setup.world.clone()),
                });
            }
            // Returns once its subscriptions are declared; the token, declared after them,
            // tells everyone else (see the readiness wait below).
            let rec = Recorder::start(&bus, &opts).await?;
            let token = bus
                .declare_token(&keys.service_alive("recorder", "0"))
                .await?;
            Some((rec, token, bus))
        }
        None => None,
    };
    let mut running: Vec<Running> = Vec::new();
    let mut robot_triggers = BTreeMap::new();
    async fn open(
        args: &ZenohArgs,
        name: &str,
        instance: &str,
        shutdown: &Shutdown,
    ) -> anyhow::Result<ServiceContext> {
        let bus = Bus::open(args, &format!("{name}.{instance}")).await?;
        Ok(ServiceContext::new(bus, name, instance, shutdown.clone()))
    }
    // A base-station service's context: on the hub's session when shared, else its own.
    let base = |name: &'static str| {
        let (hub, args, shutdown) = (&hub, connect(), shutdown.clone());
        async move {
            if share_hub {
                let bus = hub.share(&format!("{name}.0"))?;
                Ok::<_, anyhow::Error>(ServiceContext::new(bus, name, "0", shutdown))
            } else {
                open(&args, name, "0", &shutdown).await
            }
        }
    };
    {
        let contexts = BaseContexts {
            relay: base("perception-relay").await?,
            fusion: base("graph-fusion").await?,
            inference: base("inference").await?,
            policy: base("policy").await?,
        };
        let settings = BaseStationSettings {
            policy: config.policy.clone(),
            ..Default::default()
        };
        running.extend(spawn_base_station(contexts, &setup, settings));
        for r in &robots {
            // Each robot can be stopped on its own (fault injection), and stops with the rest.
            let (robot_trigger, robot_shutdown) = Shutdown::new();
            {
                let (all, t) = (shutdown.clone(), robot_trigger.clone());
                tokio::spawn(async move {
                    all.wait().await;
                    t.trigger();
                });
            }
            robot_triggers.insert(r.clone(), robot_trigger);
            let bus = Bus::open(&connect(), &format!("sim-robot.{r}")).await?;
            let ctx = ServiceContext::for_robot(bus, "sim-robot", r, robot_shutdown.clone());
            let (sim, settings) = sim_robot_of(&setup, &planned, r);
            running.push(Running {
                name: format!("sim-robot/{r}"),
                counters: ctx.counters.clone(),
                handle: tokio::spawn(async move { Ok(sim_robot::run(ctx, sim, settings).await?) }),
            });
        }
    }
    // The monitor stops after the rest, once it has their last messages (see the end).
    let (monitor_trigger, monitor_shutdown) = Shutdown::new();
    let monitor_ctx = open(&connect(), "fleet-monitor", "0", &monitor_shutdown).await?;
    let monitor_bus = monitor_ctx.bus.clone();
    let mut views = fleet_monitor::Views::default();
    if let Some(l) = &config.foxglove_ws {
        let listener = l
            .try_clone()
            .and_then(|l| {
                l.set_nonblocking(true)?;
                tokio::net::TcpListener::from_std(l)
            })
            .context("--foxglove-ws: using the listener")?;
        let options = fleet_monitor::foxglove_ws::LiveOptions {
            maps: Some(recorder::foxglove::map_source(setup.world.clone())),
            name: "sarp search".into(),
            ..Default::default()
        };
        views.foxglove_ws = Some((listener, options));
    }
    let monitor = tokio::spawn(fleet_monitor::run_with_views(
        monitor_ctx,
        fleet_monitor::MonitorSettings {
            summary_period_ms: 500,
            print: false,
            ..Default::default()
        },
        views,
    ));

    // Ready when the hub has seen the token of every process started above, by name: each
    // declares it after its subscriptions and queryables (and, opening after the ones before
    // it, has theirs), so the declarations have reached the hub's session too.
    let mut expected: Vec<String> = running
        .iter()
        .map(|r| match r.name.strip_prefix("sim-robot/") {
            Some(robot) => keys.robot_alive(robot),
            None => keys.service_alive(&r.name, "0"),
        })
        .collect();
    expected.push(keys.service_alive("fleet-monitor", "0"));
    if recorder.is_some() {
        expected.push(keys.service_alive("recorder", "0"));
    }
    tokio::select! {
        up = hub.wait_alive(&expected, READY_TIMEOUT) => up?,
        name = first_stopped(&running) => bail!("{name} stopped during start-up"),
    }
    // Who has stopped, as the monitor's and the recorder's sessions see it: a token goes after
    // its service's last message on the same links (`ServiceContext::announce`), so once a
    // session has seen every token go, it has every message they sent.
    let services_alive: Vec<String> = expected
        .iter()
        .filter(|k| **k != keys.service_alive("fleet-monitor", "0"))
        .filter(|k| **k != keys.service_alive("recorder", "0"))
        .cloned()
        .collect();
    let monitor_sees = Departures::watch(&monitor_bus, &keys.alive_all()).await?;
    drop(monitor_bus);
    let recorder_sees = match &recorder {
        Some((_, _, bus)) => Some(Departures::watch(bus, &keys.alive_all()).await?),
        None => None,
    };
    if config.inject_malformed {
        let key = keys.perception_raw(&robots[0]);
        // A shared session's relay subscribed before its token, which was waited for above.
        if !share_hub {
            hub.wait_for_subscribers(&key, READY_TIMEOUT).await?;
        }
        for (what, encoding, bytes) in MALFORMED_INPUTS {
            tracing::info!(key, what, "fault injection: malformed perception input");
            hub.put_raw(
                &key,
                bytes.to_vec(),
                sarp_bus::bus::ZEncoding::from(encoding),
            )
            .await?;
        }
    }

    let drop = config.drop_robot.clone().map(|(robot, step)| {
        let trigger = robot_triggers.get(&robot).cloned();
        (robot, step, trigger)
    });
    let dropped = std::cell::RefCell::new(Vec::<String>::new());
    let run = drive_task(
        &hub,
        &planned.spec,
        config.timeout,
        |row| {
            on_row(row);
            if let Some((robot, at, trigger)) = &drop {
                let mut dropped = dropped.borrow_mut();
                if *robot == row.robot && row.step >= *at && !dropped.contains(robot) {
                    tracing::warn!(
                        robot,
                        step = row.step,
                        "fault injection: stopping the robot"
                    );
                    if let Some(t) = trigger {
                        t.trigger();
                    }
                    dropped.push(robot.clone());
                }
            }
        },
        || {
            let dropped = dropped.borrow();
            running
                .iter()
                .find(|r| {
                    r.handle.is_finished()
                        && !dropped.iter().any(|d| r.name == format!("sim-robot/{d}"))
                })
                .map(|r| r.name.clone())
        },
    )
    .await?;
    let TaskRun {
        outcome,
        rows,
        lost,
    } = run;
    let graph = hub
        .query_snapshot(Duration::from_secs(2))
        .await?
        .map(|e| e.body);
    let mut statuses = BTreeMap::new();
    for r in &running {
        statuses.insert(r.name.clone(), r.counters.status(&r.name, "0", 0.0));
    }
    trigger.trigger();
    // The search's outcome is the task's; a service that ended badly is logged.
    join_all(running).await;
    // The monitor's summary counts everything the others sent, their last status included.
    monitor_sees
        .wait_gone(&services_alive, SHUTDOWN_TIMEOUT, "the fleet monitor")
        .await;
    monitor_trigger.trigger();
    let monitor_summary = match tokio::time::timeout(SHUTDOWN_TIMEOUT, monitor).await {
        Ok(Ok(Ok(s))) => s,
        _ => serde_json::Value::Null,
    };
    let messages_recorded = match recorder {
        Some((rec, token, bus)) => {
            let mut everyone = services_alive;
            everyone.push(keys.service_alive("fleet-monitor", "0"));
            if let Some(seen) = recorder_sees {
                seen.wait_gone(&everyone, SHUTDOWN_TIMEOUT, "the recorder")
                    .await;
            }
            std::mem::drop(token);
            let stats = rec.finish().await?;
            bus.close().await;
            stats.written
        }
        None => 0,
    };
    hub.close().await;
    Ok(SearchReport {
        found: outcome
            .reported_location
            .is_some_and(|j| planned.truth.contains(&j)),
        reported_location: outcome.reported_location,
        true_location: planned.truth.clone(),
        total_cost: outcome.total_cost,
        steps: outcome.steps,
        robots: config.robots,
        messages_recorded,
        target: planned.spec.target.clone(),
        scene: planned.spec.scene.clone(),
        placement: planned.placement,
        reason: outcome.reason,
        rows,
        graph,
        statuses,
        monitor_summary,
        lost,
    })
}
