//! The whole system in one process, for `sarp search`, the tests and the benches.
//!
//! Every service runs as in its own binary, with its own Zenoh session: one session (the
//! search client's) listens on a free loopback port, every other connects to it; no router,
//! no multicast scouting. K simulated robots stand in one ALFRED placement of the floor plan;
//! one task is assigned; the recorder (when asked) writes every message to MCAP.

use anyhow::{anyhow, bail, Context};
use recorder::{Recorder, RecorderOptions};
use sarp_bus::service::{Counters, ServiceContext, Shutdown};
use sarp_bus::{free_port, loopback_endpoint, Bus, ZenohArgs};
use sarp_eval::{Setup, SetupConfig};
use sarp_wire::{
    Action, Command, GraphSnapshot, Observation, Status, TargetObservation, TaskEvent, TaskOutcome,
    TaskSpec,
};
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
}

impl Default for SearchConfig {
    fn default() -> Self {
        Self {
            scene: "FloorPlan1".into(),
            target: None,
            robots: 1,
            seed: 1,
            record: None,
            data_dir: None,
            zenoh: ZenohArgs {
                fleet: "default".into(),
                ..Default::default()
            },
            policy: policy::PolicySettings::default(),
            timeout: Duration::from_secs(120),
            drop_robot: None,
            inject_malformed: false,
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
    /// Observation-to-command latencies (ms) seen on the bus: a robot's observation of step k
    /// to its command of step k + 1, by envelope time stamps (one clock: one process).
    #[serde(skip)]
    pub latencies_ms: Vec<f64>,
    /// Robots the policy announced as lost (`TaskEvent::RobotLost`).
    pub lost: Vec<String>,
}

/// Loads what every embedded service shares (world, detector rates, `D`, policy cache).
pub fn load_setup(data_dir: Option<PathBuf>) -> anyhow::Result<Setup> {
    Setup::load(SetupConfig {
        data_dir,
        ..Default::default()
    })
    .context("loading the world, the detector rates and the dataset D")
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

fn peer_args(base: &ZenohArgs, listen: Vec<String>, connect: Vec<String>) -> ZenohArgs {
    let mut a = base.clone();
    a.mode.get_or_insert(sarp_bus::Mode::Peer);
    a.no_multicast_scouting = true;
    // Explicit endpoints only, so nothing to scout for: don't wait out the scouting delay in
    // `open` (a user's own `--cfg scouting/delay:...` still wins, it comes later).
    a.cfg.insert(0, "scouting/delay:0".to_owned());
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

/// Malformed perception inputs, one per way a foreign perception network can get it wrong:
/// (what is wrong, Zenoh encoding, payload). `sarp search --inject-malformed` sends them.
pub const MALFORMED_INPUTS: [(&str, &str, &[u8]); 5] = [
    ("not JSON", "application/json", b"{\"robot_id\": \"r1\", "),
    (
        "score out of range",
        "application/json",
        br#"{"robot_id":"r1","seq":900,"stamp_ns":1,"pose":{"position":[1.0,1.5,0.0],"orientation_xyzw":[0,0,0,1]},"objects":[{"label":"Apple","score":1.5,"bbox_xyxy":[0,0,10,10],"centroid_camera":[0.5,-1.0,0.0]}],"relations":[]}"#,
    ),
    (
        "another robot's id on r1's key",
        "application/json",
        br#"{"robot_id":"r2","seq":901,"stamp_ns":1,"pose":{"position":[1.0,1.5,0.0],"orientation_xyzw":[0,0,0,1]},"objects":[],"relations":[]}"#,
    ),
    (
        "relation to a missing object",
        "application/json",
        br#"{"robot_id":"r1","seq":902,"stamp_ns":1,"pose":{"position":[1.0,1.5,0.0],"orientation_xyzw":[0,0,0,1]},"objects":[],"relations":[{"subject":0,"predicate":"on","object":3,"score":0.5}]}"#,
    ),
    (
        "truncated bincode",
        "application/octet-stream;sarp.RawPerception",
        &[2, 0, 0],
    ),
];

/// A task ready to assign: the spec, the ALFRED placement its robots must stand in, and where
/// the target truly is (for the report, never for the policy).
#[derive(Debug, Clone)]
pub struct PlannedTask {
    pub spec: TaskSpec,
    pub placement: usize,
    pub truth: Vec<u32>,
}

/// The task `sarp search --seed S` runs, whether the robots are embedded or separate processes
/// (`sim-robot --seed S` stands in the same placement): placement, target and first start drawn
/// as the evaluation draws a trial, the other robots spread evenly over the waypoints.
pub fn plan_task(
    setup: &Setup,
    scene: &str,
    target: Option<&str>,
    robots: usize,
    seed: u64,
) -> anyhow::Result<PlannedTask> {
    if robots == 0 {
        bail!("--robots must be at least 1");
    }
    let spec = sarp_eval::sample_trial_with(setup, scene, target, seed, 0)?;
    let n = setup.world.waypoints(scene)?.len();
    let trial = setup
        .world
        .trials(scene)
        .nth(spec.placement)
        .ok_or_else(|| anyhow!("{scene} has no placement {}", spec.placement))?;
    let truth: Vec<u32> = setup
        .world
        .scene_of(trial)?
        .waypoints_of(&spec.target)
        .into_iter()
        .map(|w| w as u32)
        .collect();
    let names: Vec<String> = (1..=robots).map(|i| format!("r{i}")).collect();
    let starts: Vec<u32> = (0..robots)
        .map(|i| ((spec.start + i * n / robots) % n) as u32)
        .collect();
    Ok(PlannedTask {
        spec: TaskSpec {
            task_id: format!("search-{seed}"),
            scene: scene.to_owned(),
            target: spec.target.clone(),
            robots: names,
            start_waypoints: starts,
            seed: spec.seed,
        },
        placement: spec.placement,
        truth,
    })
}

/// What one task did, as seen on the bus.
#[derive(Debug, Clone)]
pub struct TaskRun {
    pub outcome: TaskOutcome,
    pub rows: Vec<StepRow>,
    pub latencies_ms: Vec<f64>,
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
    tokio::time::sleep(Duration::from_millis(100)).await;
    let task = spec.clone();
    hub.put(&keys.tasks(), TaskEvent::Assigned(task)).await?;

    let mut last_obs: BTreeMap<String, (u32, TargetObservation)> = BTreeMap::new();
    let mut obs_stamp: BTreeMap<(String, u32), u64> = BTreeMap::new();
    let mut latencies_ms = Vec::new();
    let mut rows = Vec::new();
    let mut lost = Vec::new();
    let deadline = tokio::time::Instant::now() + timeout;
    let outcome: TaskOutcome = loop {
        // Commands and observations first: the final report command is printed before the end.
        tokio::select! {
            biased;
            o = observations.recv() => {
                if let Ok(r) = o? {
                    let o = r.envelope.body;
                    if o.task_id == task_id {
                        obs_stamp.insert((o.robot_id.clone(), o.step), r.envelope.stamp_ns);
                        last_obs.insert(o.robot_id.clone(), (o.waypoint, o.observation));
                    }
                }
            }
            c = commands.recv() => {
                if let Ok(r) = c? {
                    let c = r.envelope.body;
                    if c.task_id != task_id { continue; }
                    if let Some(t) = obs_stamp.get(&(c.robot_id.clone(), c.step.saturating_sub(1))) {
                        latencies_ms.push(r.envelope.stamp_ns.saturating_sub(*t) as f64 / 1e6);
                    }
                    let (at, z) = last_obs.get(&c.robot_id).copied().unwrap_or((0, TargetObservation::NotApplicable));
                    let row = StepRow {
                        step: c.step,
                        robot: c.robot_id.clone(),
                        at,
                        observation: if c.step <= 1 { "-".into() } else { obs_str(z).into() },
                        biased: c.biased,
                        belief: c.belief.clone(),
                        action: action_str(&c.action),
                    };
                    on_row(&row);
                    rows.push(row);
                }
            }
            e = events.recv() => {
                if let Ok(r) = e? {
                    // One key carries every task's events.
                    match r.envelope.body {
                        TaskEvent::Ended(o) if o.task_id == task_id => break o,
                        TaskEvent::RobotLost { task_id: t, robot_id } if t == task_id => lost.push(robot_id),
                        _ => {}
                    }
                }
            }
            _ = tokio::time::sleep_until(deadline) => bail!("the search did not end within {timeout:?}"),
        }
        if let Some(failed) = failed() {
            bail!("{failed} stopped during the search");
        }
    };

    Ok(TaskRun {
        outcome,
        rows,
        latencies_ms,
        lost,
    })
}

/// Runs one search with every service embedded. `on_row` sees each decision as it is made.
pub async fn run_search(
    config: &SearchConfig,
    setup: Arc<Setup>,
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
    let endpoint = loopback_endpoint(free_port().context("finding a free loopback port")?);
    let hub = Bus::open(
        &peer_args(&config.zenoh, vec![endpoint.clone()], vec![]),
        "sarp-search",
    )
    .await?;
    let keys = hub.keys().clone();
    let connect = || peer_args(&config.zenoh, vec![], vec![endpoint.clone()]);
    let (trigger, shutdown) = Shutdown::new();
    let recorder = match &config.record {
        Some(path) => {
            let bus = Bus::open(&connect(), "recorder").await?;
            let mut opts = RecorderOptions::new(path);
            opts.keys = vec![keys.all(), keys.alive_all()];
            let rec = Recorder::start(bus.session(), &opts).await?;
            Some((rec, bus))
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
    {
        let ctx = open(&connect(), "perception-relay", "0", &shutdown).await?;
        let labels = setup.world.layouts().labels();
        running.push(Running {
            name: "perception-relay".into(),
            counters: ctx.counters.clone(),
            handle: tokio::spawn(async move { Ok(perception_relay::run(ctx, labels).await?) }),
        });
        let ctx = open(&connect(), "graph-fusion", "0", &shutdown).await?;
        running.push(Running {
            name: "graph-fusion".into(),
            counters: ctx.counters.clone(),
            handle: tokio::spawn(async move {
                graph_fusion::run(ctx, graph_fusion::FusionSettings::default()).await?;
                Ok(())
            }),
        });
        let ctx = open(&connect(), "inference", "0", &shutdown).await?;
        let dataset = Arc::new(setup.dataset.clone());
        running.push(Running {
            name: "inference".into(),
            counters: ctx.counters.clone(),
            handle: tokio::spawn(async move {
                Ok(inference::run(ctx, dataset, inference::InferenceSettings::default()).await?)
            }),
        });
        let ctx = open(&connect(), "policy", "0", &shutdown).await?;
        let (s, p) = (setup.clone(), config.policy.clone());
        running.push(Running {
            name: "policy".into(),
            counters: ctx.counters.clone(),
            handle: tokio::spawn(async move { Ok(policy::run(ctx, s, p).await?) }),
        });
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
            let settings = sim_robot::SimRobotSettings {
                robot_id: r.clone(),
                floor_plan: config.scene.clone(),
                placement: planned.placement,
            };
            let s = setup.clone();
            running.push(Running {
                name: format!("sim-robot/{r}"),
                counters: ctx.counters.clone(),
                handle: tokio::spawn(async move { sim_robot::run(ctx, s, settings).await }),
            });
        }
    }
    let monitor_ctx = open(&connect(), "fleet-monitor", "0", &shutdown).await?;
    let monitor = tokio::spawn(fleet_monitor::run(
        monitor_ctx,
        fleet_monitor::MonitorSettings {
            summary_period_ms: 500,
            print: false,
        },
    ));

    // Wait until every service has declared its liveliness token (they do so after their
    // subscriptions), then a little longer for the declarations to reach every peer.
    let expected = 5 + config.robots;
    let deadline = tokio::time::Instant::now() + Duration::from_secs(20);
    loop {
        let count = hub.alive_count(&keys.alive_all()).await?;
        if count >= expected {
            break;
        }
        if let Some(failed) = running.iter().find(|r| r.handle.is_finished()) {
            bail!("{} stopped during start-up", failed.name);
        }
        if tokio::time::Instant::now() > deadline {
            bail!("only {count} of {expected} services and robots came up within 20 s");
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    tokio::time::sleep(Duration::from_millis(200)).await;
    if config.inject_malformed {
        let key = keys.perception_raw(&robots[0]);
        for (what, encoding, bytes) in MALFORMED_INPUTS {
            tracing::info!(key, what, "fault injection: malformed perception input");
            hub.put_raw(&key, bytes.to_vec(), zenoh::bytes::Encoding::from(encoding))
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
        latencies_ms,
        lost,
    } = run;
    let graph = graph_fusion::query_snapshot(&hub, Duration::from_secs(2))
        .await?
        .map(|e| e.body);
    // Let the last messages (status, the end) reach the recorder and monitor.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let mut statuses = BTreeMap::new();
    for r in &running {
        statuses.insert(r.name.clone(), r.counters.status(&r.name, "0", 0.0));
    }
    trigger.trigger();
    for r in running {
        match tokio::time::timeout(Duration::from_secs(5), r.handle).await {
            Ok(Ok(Ok(()))) => {}
            Ok(Ok(Err(e))) => tracing::warn!("{} ended with an error: {e:#}", r.name),
            Ok(Err(e)) => tracing::warn!("{} panicked: {e}", r.name),
            Err(_) => tracing::warn!("{} did not stop in time", r.name),
        }
    }
    let monitor_summary = match tokio::time::timeout(Duration::from_secs(5), monitor).await {
        Ok(Ok(Ok(s))) => s,
        _ => serde_json::Value::Null,
    };
    // The services' last status messages are on their way to the recorder.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let messages_recorded = match recorder {
        Some((rec, bus)) => {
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
        scene: config.scene.clone(),
        placement: planned.placement,
        reason: outcome.reason,
        rows,
        graph,
        statuses,
        monitor_summary,
        latencies_ms,
        lost,
    })
}
