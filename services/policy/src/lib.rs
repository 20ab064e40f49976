//! The policy service: for each task it gets the solved POMDP policy of (floor plan, target
//! class's detector rates, start) from `sarp_eval::Setup`'s policy cache (solved once, offline
//! style, then reused), keeps Algorithm 1's two beliefs `b` and `b'` (`SarpBelief`), and drives
//! the task's robots.
//!
//! # Several robots, one belief
//!
//! All robots of a task share one belief over the target's location; each acts from its own
//! waypoint (`pi(b')` evaluated with the robot placed at its waypoint). The task proceeds in
//! rounds, so that a run is deterministic whatever the message timing: the policy waits for
//! every active robot's observation of the round, applies them in a fixed order (robots whose
//! detector saw nothing first, then those that detected the target, each in task order: Bayes
//! updates commute, and Algorithm 1 sets `b'` from the last update, so a detection's context
//! bias is never overwritten by a later miss of the same round), then decides every robot's
//! next action. On a detection it waits until fusion has fused the round's images, asks
//! inference for `lambda` at that graph version, and biases `b'`. The first robot whose action
//! is `report_j` ends the task with `TaskEvent::Ended`.
//!
//! A robot whose liveliness token disappears (or that stays silent past a timeout) is
//! announced with `TaskEvent::RobotLost`; the task goes on with the others.

use sarp_bus::service::ServiceContext;
use sarp_bus::BusError;
use sarp_eval::Setup;
use sarp_pomdp::belief::{Evidence, SarpBelief};
use sarp_pomdp::target_search::SearchAction;
use sarp_wire::{
    Action, Command, GraphDelta, LikelihoodReply, LikelihoodRequest, Observation,
    TargetObservation, TaskEvent, TaskOutcome, TaskSpec,
};
use std::collections::{BTreeMap, HashMap};
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::{mpsc, watch};
use zenoh::sample::SampleKind;

/// Settings of the policy service (`--service-config`).
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PolicySettings {
    /// Carry the context bias into later Bayes updates (algorithm.md Section 3; off = Algorithm 1).
    pub carry_bias: bool,
    /// Rounds before the task is given up; `None`: the evaluation's limit (4 N + 10).
    pub max_rounds: Option<u32>,
    /// How long to wait for a robot's observation before it counts as lost (ms).
    pub observation_timeout_ms: u64,
    /// How long to wait for fusion to fuse a round's images (ms).
    pub fusion_timeout_ms: u64,
    /// How long to wait for inference's `lambda` (ms); without it the bias is skipped.
    pub likelihood_timeout_ms: u64,
}

impl Default for PolicySettings {
    fn default() -> Self {
        Self {
            carry_bias: false,
            max_rounds: None,
            observation_timeout_ms: 20_000,
            fusion_timeout_ms: 3_000,
            likelihood_timeout_ms: 5_000,
        }
    }
}

/// What the policy knows about fusion's progress: per robot, the last fused image seq.
#[derive(Debug, Clone, Default)]
pub struct Fused {
    pub version: u64,
    pub per_robot: BTreeMap<String, u64>,
}

enum TaskInput {
    Observation(Observation),
    Reply(LikelihoodReply),
    Lost(String),
}

#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error(transparent)]
    Eval(Box<sarp_eval::EvalError>),
    #[error(transparent)]
    World(#[from] sarp_world::WorldError),
    #[error("belief: {0}")]
    Belief(#[from] sarp_pomdp::belief::BeliefError),
    #[error("task {task}: {message}")]
    Task { task: String, message: String },
}

impl From<sarp_eval::EvalError> for PolicyError {
    fn from(e: sarp_eval::EvalError) -> Self {
        PolicyError::Eval(Box::new(e))
    }
}

impl From<Box<sarp_eval::EvalError>> for PolicyError {
    fn from(e: Box<sarp_eval::EvalError>) -> Self {
        PolicyError::Eval(e)
    }
}

/// How many ended task ids the policy remembers (to drop their late observations), and how
/// many not-yet-assigned tasks it buffers observations for.
const ENDED_TASKS_KEPT: usize = 1_000;
const EARLY_TASKS_KEPT: usize = 64;

/// Runs the policy service until the shutdown fires.
pub async fn run(
    ctx: ServiceContext,
    setup: Arc<Setup>,
    settings: PolicySettings,
) -> Result<(), PolicyError> {
    let bus = ctx.bus.clone();
    let keys = bus.keys().clone();
    let tasks = bus.subscribe::<TaskEvent>(&keys.tasks()).await?;
    let observations = bus
        .subscribe::<Observation>(&keys.observation_any())
        .await?;
    let replies = bus
        .subscribe::<LikelihoodReply>(&keys.likelihood_replies())
        .await?;
    let deltas = bus.subscribe::<GraphDelta>(&keys.graph_delta()).await?;
    let alive = bus
        .session()
        .liveliness()
        .declare_subscriber(keys.robot_alive("*"))
        .history(true)
        .await
        .map_err(|e| BusError::Zenoh {
            context: "subscribing to robot liveliness".into(),
            message: e.to_string(),
        })?;
    let _presence = ctx.announce().await?;
    let (fused_tx, fused_rx) = watch::channel(Fused::default());
    let mut running: HashMap<String, (Vec<String>, mpsc::UnboundedSender<TaskInput>)> =
        HashMap::new();
    // Observations of a task whose assignment has not arrived yet (a robot may be quicker than
    // the policy's subscription), and the tasks that ended (their late observations are
    // dropped): both bounded, the policy runs for months.
    let mut early: HashMap<String, Vec<Observation>> = HashMap::new();
    let mut early_order: std::collections::VecDeque<String> = Default::default();
    let mut ended: std::collections::VecDeque<String> = Default::default();
    tracing::info!("policy up");
    loop {
        tokio::select! {
            msg = tasks.recv() => {
                let Ok(msg) = msg else { break };
                let Ok(r) = msg else { ctx.counters.rejected(); continue };
                ctx.counters.received_envelope(&r.envelope.sender, &r.key, r.envelope.seq);
                match r.envelope.body {
                    TaskEvent::Assigned(spec) => {
                        if running.contains_key(&spec.task_id) {
                            continue;
                        }
                        let (tx, rx) = mpsc::unbounded_channel();
                        for o in early.remove(&spec.task_id).unwrap_or_default() {
                            let _ = tx.send(TaskInput::Observation(o));
                        }
                        running.insert(spec.task_id.clone(), (spec.robots.clone(), tx));
                        let ctx = ctx.clone();
                        let setup = setup.clone();
                        let settings = settings.clone();
                        let fused = fused_rx.clone();
                        tokio::spawn(async move {
                            let task = spec.task_id.clone();
                            if let Err(e) = run_task(&ctx, setup, &settings, spec, rx, fused).await {
                                tracing::error!(task, "task failed: {e}");
                                let outcome = TaskOutcome { task_id: task.clone(), reported_location: None, total_cost: 0.0, steps: 0, reason: format!("failed: {e}") };
                                let _ = ctx.bus.put(&ctx.bus.keys().tasks(), TaskEvent::Ended(outcome)).await;
                            }
                        });
                    }
                    TaskEvent::Ended(o) => {
                        running.remove(&o.task_id);
                        early.remove(&o.task_id);
                        if !ended.contains(&o.task_id) {
                            ended.push_back(o.task_id);
                            if ended.len() > ENDED_TASKS_KEPT {
                                ended.pop_front();
                            }
                        }
                    }
                    TaskEvent::RobotLost { .. } => {}
                }
            }
            msg = observations.recv() => {
                let Ok(msg) = msg else { break };
                let Ok(r) = msg else { ctx.counters.rejected(); continue };
                ctx.counters.received_envelope(&r.envelope.sender, &r.key, r.envelope.seq);
                let o = r.envelope.body;
                if keys.robot_of(&r.key) != Some(o.robot_id.as_str()) {
                    ctx.counters.rejected();
                    tracing::warn!(key = r.key, robot = o.robot_id, "observation for another robot's key; rejected");
                    continue;
                }
                match running.get(&o.task_id) {
                    Some((_, tx)) => { let _ = tx.send(TaskInput::Observation(o)); }
                    None if ended.contains(&o.task_id) => {
                        ctx.counters.add_extra("late_observations", 1.0);
                        tracing::debug!(task = o.task_id, robot = o.robot_id, "observation after the task ended; dropped");
                    }
                    None => {
                        if !early.contains_key(&o.task_id) {
                            early_order.push_back(o.task_id.clone());
                            while early_order.len() > EARLY_TASKS_KEPT {
                                if let Some(old) = early_order.pop_front() {
                                    if early.remove(&old).is_some() {
                                        tracing::warn!(task = old, "observations of a task never assigned; dropped");
                                    }
                                }
                            }
                        }
                        early.entry(o.task_id.clone()).or_default().push(o);
                    }
                }
            }
            msg = replies.recv() => {
                let Ok(msg) = msg else { break };
                let Ok(r) = msg else { ctx.counters.rejected(); continue };
                ctx.counters.received_envelope(&r.envelope.sender, &r.key, r.envelope.seq);
                if let Some((_, tx)) = running.get(&r.envelope.body.task_id) {
                    let _ = tx.send(TaskInput::Reply(r.envelope.body));
                }
            }
            msg = deltas.recv() => {
                let Ok(msg) = msg else { break };
                let Ok(r) = msg else { ctx.counters.rejected(); continue };
                ctx.counters.received_envelope(&r.envelope.sender, &r.key, r.envelope.seq);
                let d = r.envelope.body;
                fused_tx.send_modify(|f| {
                    f.version = f.version.max(d.version);
                    let e = f.per_robot.entry(d.source_robot.clone()).or_insert(d.source_seq);
                    *e = (*e).max(d.source_seq);
                });
            }
            sample = alive.recv_async() => {
                let Ok(sample) = sample else { break };
                if sample.kind() == SampleKind::Delete {
                    if let Some(robot) = keys.robot_of(sample.key_expr().as_str()) {
                        tracing::warn!(robot, "robot liveliness lost");
                        for (robots, tx) in running.values() {
                            if robots.iter().any(|r| r == robot) {
                                let _ = tx.send(TaskInput::Lost(robot.to_owned()));
                            }
                        }
                    }
                }
            }
            _ = ctx.shutdown.wait() => break,
        }
        running.retain(|_, (_, tx)| !tx.is_closed());
    }
    Ok(())
}

fn to_wire(a: SearchAction) -> Action {
    match a {
        SearchAction::Go(j) => Action::Go(j as u32),
        SearchAction::Report(j) => Action::Report(j as u32),
    }
}

/// The decision of one robot from its waypoint on the shared `b'`.
pub fn decide(
    solved: &sarp_eval::setup::Solved,
    acting: &[f64],
    robot_at: usize,
) -> Result<SearchAction, Box<sarp_eval::EvalError>> {
    let config = |m: String| Box::new(sarp_eval::EvalError::Config(m));
    let full = solved
        .model
        .full_belief(acting, robot_at)
        .map_err(|e| config(format!("belief at waypoint {robot_at}: {e}")))?;
    let a = solved
        .policy
        .action(&full)
        .map_err(|e| config(format!("policy: {e}")))?;
    solved
        .model
        .decode_action(a)
        .ok_or_else(|| config(format!("policy chose action {a} outside the model")))
}

async fn run_task(
    ctx: &ServiceContext,
    setup: Arc<Setup>,
    settings: &PolicySettings,
    spec: TaskSpec,
    mut inbox: mpsc::UnboundedReceiver<TaskInput>,
    mut fused: watch::Receiver<Fused>,
) -> Result<(), PolicyError> {
    let bus = &ctx.bus;
    let keys = bus.keys().clone();
    let task = spec.task_id.clone();
    let terr = |message: String| PolicyError::Task {
        task: task.clone(),
        message,
    };
    if spec.robots.is_empty() || spec.start_waypoints.len() != spec.robots.len() {
        return Err(terr(
            "a task needs robots and one start waypoint per robot".into(),
        ));
    }
    let waypoints = setup.world.waypoints(&spec.scene)?;
    let n = waypoints.len();
    let start0 = spec.start_waypoints[0] as usize;
    let q = setup.quantised_rates(&spec.target);
    let solved = {
        let setup = setup.clone();
        let scene = spec.scene.clone();
        tokio::task::spawn_blocking(move || setup.policy(&scene, q, start0).map_err(Box::new))
            .await
            .map_err(|e| terr(format!("solver thread: {e}")))??
    };
    ctx.counters.add_extra("policies_used", 1.0);
    let model = &solved.model;
    let mut belief = SarpBelief::new(model, start0, settings.carry_bias)?;
    let max_rounds = settings
        .max_rounds
        .unwrap_or(sarp_eval::trial::step_limit(n) as u32);
    let mut active: Vec<String> = spec.robots.clone();
    let mut at: BTreeMap<String, usize> = BTreeMap::new();
    let mut buffered: Vec<Observation> = Vec::new();
    let mut total_cost = 0.0;
    let mut request_id = 0u64;
    let mut step = 0u32;
    tracing::info!(task, scene = spec.scene, target = spec.target, robots = ?spec.robots, "task started");
    let end = |reported: Option<u32>, steps: u32, cost: f64, reason: &str| TaskOutcome {
        task_id: task.clone(),
        reported_location: reported,
        total_cost: cost,
        steps,
        reason: reason.to_owned(),
    };
    let outcome = loop {
        // Collect this round's observations.
        let mut round: BTreeMap<String, Observation> = BTreeMap::new();
        buffered.retain(|o| {
            if o.step == step && active.contains(&o.robot_id) {
                round.insert(o.robot_id.clone(), o.clone());
                false
            } else {
                o.step > step
            }
        });
        let deadline =
            tokio::time::Instant::now() + Duration::from_millis(settings.observation_timeout_ms);
        while active.iter().any(|r| !round.contains_key(r)) {
            let input = tokio::select! {
                i = inbox.recv() => i,
                _ = tokio::time::sleep_until(deadline) => None,
                _ = ctx.shutdown.wait() => return Ok(()),
            };
            match input {
                Some(TaskInput::Observation(o)) => {
                    if !spec.robots.contains(&o.robot_id) {
                        ctx.counters.rejected();
                    } else if o.step == step && active.contains(&o.robot_id) {
                        round.insert(o.robot_id.clone(), o);
                    } else if o.step > step {
                        buffered.push(o);
                    }
                }
                Some(TaskInput::Lost(r)) => {
                    if let Some(i) = active.iter().position(|a| *a == r) {
                        active.remove(i);
                        round.remove(&r);
                        bus.put(
                            &keys.tasks(),
                            TaskEvent::RobotLost {
                                task_id: task.clone(),
                                robot_id: r,
                            },
                        )
                        .await?;
                    }
                }
                Some(TaskInput::Reply(_)) => {}
                None => {
                    let silent: Vec<String> = active
                        .iter()
                        .filter(|r| !round.contains_key(*r))
                        .cloned()
                        .collect();
                    for r in silent {
                        tracing::warn!(task, robot = r, step, "no observation in time: robot lost");
                        active.retain(|a| *a != r);
                        bus.put(
                            &keys.tasks(),
                            TaskEvent::RobotLost {
                                task_id: task.clone(),
                                robot_id: r,
                            },
                        )
                        .await?;
                    }
                }
            }
        }
        if active.is_empty() {
            break end(None, step, total_cost, "no robots left");
        }
        let order: Vec<&Observation> = {
            let mut v: Vec<&Observation> =
                spec.robots.iter().filter_map(|r| round.get(r)).collect();
            v.sort_by_key(|o| o.observation == TargetObservation::Detected);
            v
        };
        let mut biased = false;
        if step > 0 {
            let detected = order
                .iter()
                .any(|o| o.observation == TargetObservation::Detected);
            let lambda = if detected {
                // Wait until fusion has the round's images, then ask inference.
                let need: Vec<(String, u64)> = order
                    .iter()
                    .filter_map(|o| o.local_graph_seq.map(|s| (o.robot_id.clone(), s)))
                    .collect();
                let waited = tokio::time::timeout(
                    Duration::from_millis(settings.fusion_timeout_ms),
                    fused.wait_for(|f| {
                        need.iter()
                            .all(|(r, s)| f.per_robot.get(r).is_some_and(|x| x >= s))
                    }),
                )
                .await
                .is_ok();
                if !waited {
                    tracing::warn!(
                        task,
                        step,
                        "fusion did not report the round's images in time"
                    );
                }
                let version = fused.borrow().version;
                request_id += 1;
                let req = LikelihoodRequest {
                    task_id: task.clone(),
                    request_id,
                    target: spec.target.clone(),
                    min_graph_version: version,
                    waypoints: waypoints.positions.clone(),
                    radius_m: sarp_world::VISIBILITY_M,
                };
                bus.put(&keys.likelihood_requests(), req).await?;
                ctx.counters.published();
                let deadline = tokio::time::Instant::now()
                    + Duration::from_millis(settings.likelihood_timeout_ms);
                let mut lambda = None;
                while lambda.is_none() {
                    let input = tokio::select! {
                        i = inbox.recv() => i,
                        _ = tokio::time::sleep_until(deadline) => None,
                        _ = ctx.shutdown.wait() => return Ok(()),
                    };
                    match input {
                        Some(TaskInput::Reply(r)) if r.request_id == request_id => {
                            lambda = Some(r.lambda)
                        }
                        Some(TaskInput::Reply(_)) => {}
                        Some(TaskInput::Observation(o)) => buffered.push(o),
                        Some(TaskInput::Lost(r)) => {
                            if active.contains(&r) {
                                active.retain(|a| *a != r);
                                bus.put(
                                    &keys.tasks(),
                                    TaskEvent::RobotLost {
                                        task_id: task.clone(),
                                        robot_id: r,
                                    },
                                )
                                .await?;
                            }
                        }
                        None => break,
                    }
                }
                if lambda.is_none() {
                    tracing::warn!(
                        task,
                        step,
                        "no likelihood from inference in time: no bias this round"
                    );
                    ctx.counters.add_extra("likelihood_timeouts", 1.0);
                }
                lambda.filter(|l| l.len() == n)
            } else {
                None
            };
            for o in &order {
                total_cost += o.cost;
                let Some(Action::Go(j)) = o.action else {
                    continue;
                };
                let after = o.waypoint as usize;
                let ones = vec![1.0; n];
                let ev = match (&o.observation, &lambda) {
                    (TargetObservation::Detected, Some(l)) => {
                        biased = true;
                        Evidence::Detected(l)
                    }
                    // No lambda from inference: Bayes only (lambda = 1 everywhere).
                    (TargetObservation::Detected, None) => Evidence::Detected(&ones),
                    _ => Evidence::NotDetected,
                };
                belief.update(model.go(j as usize), after, ev)?;
            }
        }
        for o in &order {
            at.insert(o.robot_id.clone(), o.waypoint as usize);
        }
        if step >= max_rounds {
            break end(None, step, total_cost, "step limit");
        }
        // Decide for each active robot, in task order; a report ends the task.
        step += 1;
        let mut report = None;
        let mut commands = Vec::new();
        for r in spec.robots.iter().filter(|r| active.contains(r)) {
            let r_at = at.get(r).copied().unwrap_or(start0);
            let action = to_wire(decide(&solved, belief.acting(), r_at)?);
            commands.push((r.clone(), action));
            if let Action::Report(j) = action {
                report = Some(j);
                commands.retain(|(_, a)| matches!(a, Action::Report(_)));
                break;
            }
        }
        for (r, action) in commands {
            let cmd = Command {
                task_id: task.clone(),
                robot_id: r.clone(),
                step,
                action,
                belief: belief.acting().to_vec(),
                biased,
            };
            bus.put(&keys.command(&r), cmd).await?;
            ctx.counters.published();
        }
        if let Some(j) = report {
            break end(Some(j), step, total_cost, "reported");
        }
    };
    tracing::info!(task, reported = ?outcome.reported_location, cost = outcome.total_cost, steps = outcome.steps, reason = outcome.reason, "task ended");
    bus.put(&keys.tasks(), TaskEvent::Ended(outcome)).await?;
    ctx.counters.add_extra("tasks_ended", 1.0);
    Ok(())
}
