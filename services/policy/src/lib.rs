//! The policy service: the bus adapter of `sarp_agent::Task`. It turns each task's robot
//! observations into the agent's round inputs, fetches `lambda` from inference when the round
//! calls for it, and publishes the agent's actions as commands. Every decision is the agent's
//! (see `sarp_agent::task` for the round semantics); this crate only waits for messages.
//!
//! A round waits for every active robot's observation of that round. When the agent wants
//! `lambda`, the service asks inference at once, naming the round's images; inference answers
//! once fusion's deltas say it has fused them (each delta names its image's robot and seq), and
//! the service passes the reply to the step; without a reply in time the step runs with no bias
//! (`lambda = 1`), and the `likelihood_timeouts` counter says so. A robot whose liveliness token disappears for longer
//! than `robot_lost_grace_ms` (a router restart takes every token away for a moment), or that
//! stays silent past a timeout, is announced with `TaskEvent::RobotLost`; the task goes on
//! with the others. While a round waits for a robot's observation, the robot's command is sent
//! again every `command_resend_ms` (`commands_resent`), so a command or an observation lost
//! while the router was down does not stall the task.

pub mod journal;
mod round;
pub mod solve;
mod task;

use round::{Fused, TaskInput};
use sarp_agent::{Method, Planner};
use sarp_bus::service::ServiceContext;
use sarp_bus::BusError;
use sarp_wire::{GraphDelta, LikelihoodReply, Observation, Rejection, TaskEvent, TaskOutcome};
use sarp_world::World;
use std::collections::{HashMap, VecDeque};
use std::sync::Arc;
use task::run_task;
use tokio::sync::{mpsc, watch};

/// Settings of the policy service (`--service-config`).
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PolicySettings {
    /// The agent: `sarp` (Algorithm 1), `sarp_carry_bias`, `sarp_prior` (SARP starting from
    /// the context prior of the graph the fleet already holds, when it holds one), `uniform`
    /// or `predefined`. CORPP needs its rules table and runs only in the evaluation.
    pub method: String,
    /// `sarp_prior`'s mixing weight `e`: `b0 = (1 - e) normalise(lambda0) + e uniform`.
    pub prior_mix: f64,
    /// Carry the context bias into later Bayes updates (same as `method: sarp_carry_bias`).
    pub carry_bias: bool,
    /// How the robots of a task share the decision: `sequential` (each on the belief after the
    /// earlier robots' looks) or `none` (all on the same belief).
    pub coordination: String,
    /// Whether each robot's first image, where it starts, updates the belief: `use` (the
    /// default), or `skip` (the paper's loop acts before it observes; Table I runs it so).
    pub first_look: String,
    /// Under `sequential` coordination, which robot of a round takes its turn first: `mass`
    /// (the default: the one whose proposed look holds the most belief, a report first) or
    /// `task` (robot 0 first, the rule before 2026-12-22).
    pub turn_order: String,
    /// Rounds before the task is given up; `None`: the agent's step limit (4 N + 10).
    pub max_rounds: Option<u32>,
    /// How long to wait for a robot's observation before it counts as lost (ms).
    pub observation_timeout_ms: u64,
    /// How long inference is asked to wait for fusion to fuse a round's images (ms), before it
    /// answers on the graph it has.
    pub fusion_timeout_ms: u64,
    /// How long to wait for inference's `lambda` (ms); without it the bias is skipped.
    pub likelihood_timeout_ms: u64,
    /// While a round waits for a robot's observation, its command is sent again this often
    /// (ms): a command or observation lost while a router was down is made good (the robot
    /// answers a repeated command with its observation again). 0: never.
    pub command_resend_ms: u64,
    /// How long a robot's liveliness token may be gone before the robot is lost (ms): a
    /// router restart takes every token away until the clients have reconnected.
    pub robot_lost_grace_ms: u64,
    /// Where the task journals go (`policy --state-dir DIR`, see [`journal`]): a restarted
    /// policy picks up the tasks it finds there. None: tasks live in memory only.
    pub state_dir: Option<std::path::PathBuf>,
}

impl Default for PolicySettings {
    fn default() -> Self {
        Self {
            method: "sarp".into(),
            prior_mix: 0.1,
            carry_bias: false,
            coordination: "sequential".into(),
            first_look: "use".into(),
            turn_order: "mass".into(),
            max_rounds: None,
            observation_timeout_ms: 20_000,
            fusion_timeout_ms: 3_000,
            likelihood_timeout_ms: 5_000,
            command_resend_ms: 2_000,
            robot_lost_grace_ms: 5_000,
            state_dir: None,
        }
    }
}

impl PolicySettings {
    /// The coordination these settings name.
    pub fn coordination(&self) -> Result<sarp_agent::Coordination, PolicyError> {
        self.coordination
            .parse()
            .map_err(|_| PolicyError::Coordination(self.coordination.clone()))
    }

    /// The first look these settings name.
    pub fn first_look(&self) -> Result<sarp_agent::FirstLook, PolicyError> {
        self.first_look
            .parse()
            .map_err(|_| PolicyError::FirstLook(self.first_look.clone()))
    }

    /// The turn order these settings name.
    pub fn turn_order(&self) -> Result<sarp_agent::TurnOrder, PolicyError> {
        self.turn_order
            .parse()
            .map_err(|_| PolicyError::TurnOrder(self.turn_order.clone()))
    }

    /// The method these settings select.
    pub fn method(&self) -> Result<Method, PolicyError> {
        match Method::parse(&self.method) {
            Some(Method::Sarp) if self.carry_bias => Ok(Method::SarpCarryBias),
            Some(Method::Corpp) | None => Err(PolicyError::Method(self.method.clone())),
            Some(m) => Ok(m),
        }
    }
}

/// What the policy plans with: the maps (floor plans and their waypoints) and the planner
/// (measured detector rates, policy cache).
#[derive(Debug, Clone)]
pub struct Maps {
    pub world: Arc<World>,
    pub planner: Arc<Planner>,
}

#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error(transparent)]
    Agent(#[from] sarp_agent::AgentError),
    #[error(transparent)]
    World(#[from] sarp_world::WorldError),
    #[error("unknown or unsupported method {0:?}: the policy service runs sarp, sarp_carry_bias, sarp_prior, uniform and predefined")]
    Method(String),
    #[error("unknown coordination {0:?}: expected sequential or none")]
    Coordination(String),
    #[error("unknown first_look {0:?}: expected use or skip")]
    FirstLook(String),
    #[error("unknown turn_order {0:?}: expected mass or task")]
    TurnOrder(String),
    #[error("task {task}: {source}")]
    Solver {
        task: String,
        #[source]
        source: solve::SolveThreadError,
    },
}

/// How many ended tasks the policy remembers (to drop their late observations, and to answer a
/// repeated assignment with the task's end again), and how many not-yet-assigned tasks it
/// buffers observations for.
const ENDED_TASKS_KEPT: usize = 1_000;
const EARLY_TASKS_KEPT: usize = 64;
/// How many observations of one not-yet-assigned task it keeps (a task's robots' step-0
/// observations are what races its assignment).
const EARLY_OBSERVATIONS_KEPT: usize = 1_024;

/// The journals in the state directory, read back (a torn tail cut); one that cannot be read
/// is reported, counted and renamed `*.bad`, so that it is not tried at every start.
fn resumable(
    ctx: &ServiceContext,
    settings: &PolicySettings,
) -> Vec<(std::path::PathBuf, journal::Resumed)> {
    let Some(dir) = &settings.state_dir else {
        return Vec::new();
    };
    let paths = match journal::list(dir) {
        Ok(p) => p,
        Err(e) => {
            tracing::error!("cannot list the task journals: {e}");
            ctx.counters.add_extra("journal_errors", 1.0);
            return Vec::new();
        }
    };
    let mut out = Vec::new();
    for path in paths {
        match journal::read(&path) {
            Ok(r) => {
                if r.cut_bytes > 0 {
                    tracing::warn!(path = %path.display(), cut_bytes = r.cut_bytes, "torn last line of a task journal cut");
                    ctx.counters.add_extra("journal_tail_cut", 1.0);
                }
                out.push((path, r));
            }
            Err(e) => {
                tracing::error!("{e}; set aside as .bad");
                ctx.counters.add_extra("journal_errors", 1.0);
                let _ = std::fs::rename(&path, path.with_extension("jsonl.bad"));
            }
        }
    }
    out
}

/// Runs one task (a new one, or one resumed from its journal) and publishes its end.
#[allow(clippy::too_many_arguments)]
fn spawn_task(
    ctx: &ServiceContext,
    maps: &Maps,
    settings: &PolicySettings,
    method: Method,
    spec: sarp_wire::TaskSpec,
    rx: mpsc::UnboundedReceiver<TaskInput>,
    fused: watch::Receiver<Fused>,
    known: u64,
    resume: Option<(std::path::PathBuf, journal::Resumed)>,
) {
    let (ctx, maps, settings) = (ctx.clone(), maps.clone(), settings.clone());
    tokio::spawn(async move {
        let task = spec.task_id.clone();
        let outcome = match run_task(
            &ctx, &maps, &settings, method, spec, rx, fused, known, resume,
        )
        .await
        {
            Ok(Some(o)) => o,
            Ok(None) => return,
            Err(e) => {
                tracing::error!(task, "task failed: {e}");
                TaskOutcome {
                    task_id: task,
                    reported_location: None,
                    total_cost: 0.0,
                    steps: 0,
                    reason: format!("failed: {e}"),
                }
            }
        };
        tracing::info!(task = outcome.task_id, reported = ?outcome.reported_location, cost = outcome.total_cost, steps = outcome.steps, reason = outcome.reason, "task ended");
        if let Err(e) = ctx
            .bus
            .put(&ctx.bus.keys().tasks(), TaskEvent::Ended(outcome))
            .await
        {
            tracing::warn!("cannot publish the end of a task: {e}");
        }
        ctx.counters.add_extra("tasks_ended", 1.0);
    });
}

/// Runs the policy service until the shutdown fires.
pub async fn run(
    ctx: ServiceContext,
    maps: Maps,
    settings: PolicySettings,
) -> Result<(), PolicyError> {
    let method = settings.method()?;
    settings.coordination()?;
    settings.first_look()?;
    settings.turn_order()?;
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
        .subscribe_liveliness(&keys.robot_alive("*"), true)
        .await?;
    let presence = ctx.announce().await?;
    let (fused_tx, fused_rx) = watch::channel(Fused::default());
    let mut running: HashMap<String, (Vec<String>, mpsc::UnboundedSender<TaskInput>)> =
        HashMap::new();
    // The tasks a policy before this one was running: picked up from their journals.
    for (path, resumed) in resumable(&ctx, &settings) {
        let spec = resumed.header.spec.clone();
        if running.contains_key(&spec.task_id) {
            continue;
        }
        tracing::info!(
            task = spec.task_id,
            rounds = resumed.rounds.len(),
            cut_bytes = resumed.cut_bytes,
            "resuming a task from its journal"
        );
        ctx.counters.add_extra("tasks_resumed", 1.0);
        let (tx, rx) = mpsc::unbounded_channel();
        running.insert(spec.task_id.clone(), (spec.robots.clone(), tx));
        let known = fused_rx.borrow().version;
        spawn_task(
            &ctx,
            &maps,
            &settings,
            method,
            spec,
            rx,
            fused_rx.clone(),
            known,
            Some((path, resumed)),
        );
    }
    // Observations of a task whose assignment has not arrived yet, and the tasks that ended
    // with their outcomes (their late observations are dropped; a repeated assignment is
    // answered with the end again): both bounded, the policy runs for months.
    let mut early: HashMap<String, Vec<Observation>> = HashMap::new();
    let mut early_order: VecDeque<String> = VecDeque::new();
    let mut ended: VecDeque<TaskOutcome> = VecDeque::new();
    let has_ended =
        |ended: &VecDeque<TaskOutcome>, task: &str| ended.iter().any(|o| o.task_id == task);
    // Robots of running tasks whose token went, and when they count as lost.
    let mut missing: HashMap<String, tokio::time::Instant> = HashMap::new();
    let grace = std::time::Duration::from_millis(settings.robot_lost_grace_ms);
    let mut tick = tokio::time::interval(std::time::Duration::from_millis(100));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    tracing::info!(method = method.as_str(), "policy up");
    loop {
        tokio::select! {
            msg = tasks.recv() => {
                let Ok(msg) = msg else { break };
                let Some(r) = ctx.counters.admit(msg) else { continue };
                match r.envelope.body {
                    // An assignment comes again while its sender has seen no command of the
                    // task (`sarp_system::drive_task`): one task, started once.
                    TaskEvent::Assigned(spec) if !running.contains_key(&spec.task_id) && !has_ended(&ended, &spec.task_id) => {
                        let (tx, rx) = mpsc::unbounded_channel();
                        for o in early.remove(&spec.task_id).unwrap_or_default() {
                            let _ = tx.send(TaskInput::Observation(o));
                        }
                        running.insert(spec.task_id.clone(), (spec.robots.clone(), tx));
                        // The graph the fleet held when the task was assigned (before its own images).
                        let known = fused_rx.borrow().version;
                        spawn_task(&ctx, &maps, &settings, method, spec, rx, fused_rx.clone(), known, None);
                    }
                    TaskEvent::Assigned(spec) => {
                        ctx.counters.add_extra("assignments_repeated", 1.0);
                        // Whoever assigns it again has not heard of its end: that end went
                        // while the router was down (puts are not queued). Say it again.
                        if let Some(o) = ended.iter().find(|o| o.task_id == spec.task_id) {
                            tracing::info!(task = o.task_id, "a repeated assignment of an ended task: its end sent again");
                            if let Err(e) = bus.put(&keys.tasks(), TaskEvent::Ended(o.clone())).await {
                                tracing::warn!("cannot publish the end of a task again: {e}");
                            }
                            ctx.counters.add_extra("ends_resent", 1.0);
                        }
                    }
                    TaskEvent::RobotLost { .. } => {}
                    TaskEvent::Ended(o) => {
                        running.remove(&o.task_id);
                        early.remove(&o.task_id);
                        if !has_ended(&ended, &o.task_id) {
                            ended.push_back(o);
                            if ended.len() > ENDED_TASKS_KEPT {
                                ended.pop_front();
                            }
                        }
                    }
                }
            }
            msg = observations.recv() => {
                let Ok(msg) = msg else { break };
                // Another robot's observation on a robot's key is refused by `admit`; one of a
                // running task from a robot not in it here, and a flood of observations of a
                // task never assigned by the bound on what is kept for it.
                let Some(r) = ctx.counters.admit_with(msg, |r| {
                    let o = &r.envelope.body;
                    match running.get(&o.task_id) {
                        Some((robots, _)) if !robots.contains(&o.robot_id) => Err(Rejection::UnknownRobot(o.robot_id.clone())),
                        None if early.get(&o.task_id).is_some_and(|e| e.len() >= EARLY_OBSERVATIONS_KEPT) => Err(Rejection::Overloaded("the observations of a task not yet assigned")),
                        _ => Ok(()),
                    }
                }) else { continue };
                let o = r.envelope.body;
                if let Some((_, tx)) = running.get(&o.task_id) {
                    let _ = tx.send(TaskInput::Observation(o));
                } else if has_ended(&ended, &o.task_id) {
                    ctx.counters.add_extra("late_observations", 1.0);
                } else {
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
            msg = replies.recv() => {
                let Ok(msg) = msg else { break };
                let Some(r) = ctx.counters.admit(msg) else { continue };
                if let Some((_, tx)) = running.get(&r.envelope.body.task_id) {
                    let _ = tx.send(TaskInput::Reply(r.envelope.body));
                }
            }
            msg = deltas.recv() => {
                let Ok(msg) = msg else { break };
                let Some(r) = ctx.counters.admit(msg) else { continue };
                let d = r.envelope.body;
                fused_tx.send_modify(|f| f.record(&d));
            }
            change = alive.recv() => {
                let Ok(change) = change else { break };
                let Some(robot) = keys.robot_of(&change.key) else { continue };
                if change.alive {
                    if missing.remove(robot).is_some() {
                        tracing::info!(robot, "robot liveliness back within the grace period");
                        ctx.counters.add_extra("robots_returned", 1.0);
                    }
                } else if running.values().any(|(rs, tx)| !tx.is_closed() && rs.iter().any(|r| r == robot)) {
                    // Only a robot of a running task is news; one leaving after its task
                    // ended (a normal shutdown) is not. It is lost unless its token comes
                    // back within the grace period (a router restart, a link that recovers).
                    missing.entry(robot.to_owned()).or_insert_with(|| tokio::time::Instant::now() + grace);
                }
            }
            _ = tick.tick(), if !missing.is_empty() => {}
            _ = ctx.shutdown.wait() => break,
        }
        running.retain(|_, (_, tx)| !tx.is_closed());
        let now = tokio::time::Instant::now();
        let gone: Vec<String> = missing
            .iter()
            .filter(|(_, t)| **t <= now)
            .map(|(r, _)| r.clone())
            .collect();
        for robot in gone {
            missing.remove(&robot);
            let tasks = running.values().filter(|(rs, _)| rs.contains(&robot));
            for (_, tx) in tasks {
                tracing::warn!(robot, "robot liveliness lost during a task");
                let _ = tx.send(TaskInput::Lost(robot.clone()));
            }
        }
    }
    // The last status goes out before the token goes.
    presence.close().await;
    Ok(())
}
