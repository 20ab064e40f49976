//! The task's driver: assigns a task on the bus and follows it to its end, turning every
//! command into a [`StepRow`].
//!
//! A command of step k is decided on the robot's observation of step k - 1; the two come from
//! different sessions and may arrive in either order, so [`Follow`] keeps a command until that
//! observation is in, and a command sent again (its observation was late) stays one decision:
//! one row.

use crate::{action_str, obs_str, StepRow, END_GRACE, READY_TIMEOUT, TASK_QUIET};
use anyhow::bail;
use sarp_bus::bus::Received;
use sarp_bus::{Bus, TypedSubscriber};
use sarp_wire::{Command, Observation, TargetObservation, TaskEvent, TaskOutcome, TaskSpec};
use std::collections::{BTreeMap, BTreeSet};
use std::time::Duration;

/// What one task did, as seen on the bus.
#[derive(Debug, Clone)]
pub struct TaskRun {
    pub outcome: TaskOutcome,
    pub rows: Vec<StepRow>,
    pub lost: Vec<String>,
}

/// An observation as a row needs it: its stamp, waypoint and outcome.
type Seen = (u64, u32, TargetObservation);

/// What the driver has heard of its task: observations by (robot, step), commands waiting for
/// the observation they were decided on, the rows made, the robots lost.
struct Follow<F> {
    task_id: String,
    seen: BTreeMap<(String, u32), Seen>,
    pending: Vec<(Command, u64)>,
    commanded: BTreeSet<(String, u32)>,
    rows: Vec<StepRow>,
    lost: Vec<String>,
    on_row: F,
}

impl<F: FnMut(&StepRow)> Follow<F> {
    fn new(task_id: String, on_row: F) -> Self {
        Self {
            task_id,
            seen: BTreeMap::new(),
            pending: Vec::new(),
            commanded: BTreeSet::new(),
            rows: Vec::new(),
            lost: Vec::new(),
            on_row,
        }
    }

    /// Keeps the first observation of each (robot, step) of the task; whether it was of the
    /// task.
    fn observation(&mut self, r: Received<Observation>) -> bool {
        let o = r.envelope.body;
        if o.task_id != self.task_id {
            return false;
        }
        self.seen.entry((o.robot_id, o.step)).or_insert((
            r.envelope.stamp_ns,
            o.waypoint,
            o.observation,
        ));
        true
    }

    /// Keeps a command of the task until its observation is in; whether it was of the task.
    fn command(&mut self, r: Received<Command>) -> bool {
        let c = r.envelope.body;
        if c.task_id != self.task_id {
            return false;
        }
        if self.commanded.insert((c.robot_id.clone(), c.step)) {
            self.pending.push((c, r.envelope.stamp_ns));
        }
        true
    }

    /// Makes the rows of the commands whose observation is in.
    fn emit_ready(&mut self) {
        let pending = std::mem::take(&mut self.pending);
        for (c, stamp) in pending {
            match self.seen.get(&decided_on(&c)).copied() {
                Some(before) => self.emit(&c, stamp, Some(before)),
                None => self.pending.push((c, stamp)),
            }
        }
    }

    /// Whether a command still waits for its observation.
    fn missing(&self) -> bool {
        self.pending
            .iter()
            .any(|(c, _)| !self.seen.contains_key(&decided_on(c)))
    }

    /// The policy published every command before the end, but the observation a last command
    /// was decided on may come after it: the policy can hear it first and end the task before
    /// it reaches us (in the embedded search it shares the hub's session, where its end is
    /// handed over at once). Waits a little for those ([`END_GRACE`]).
    async fn last_observations(
        &mut self,
        observations: &TypedSubscriber<Observation>,
    ) -> anyhow::Result<()> {
        let grace = tokio::time::Instant::now() + END_GRACE;
        while self.missing() {
            let Ok(o) = tokio::time::timeout_at(grace, observations.recv()).await else {
                break;
            };
            if let Some(r) = readable(o?) {
                self.observation(r);
            }
        }
        Ok(())
    }

    /// The task's run: the commands still waiting (a robot lost) get rows without a position.
    fn finish(mut self, outcome: TaskOutcome) -> TaskRun {
        for (c, stamp) in std::mem::take(&mut self.pending) {
            let before = self.seen.get(&decided_on(&c)).copied();
            self.emit(&c, stamp, before);
        }
        TaskRun {
            outcome,
            rows: self.rows,
            lost: self.lost,
        }
    }

    fn emit(&mut self, c: &Command, stamp: u64, before: Option<Seen>) {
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
        (self.on_row)(&row);
        self.rows.push(row);
    }
}

/// The (robot, step) of the observation command `c` was decided on.
fn decided_on(c: &Command) -> (String, u32) {
    (c.robot_id.clone(), c.step.saturating_sub(1))
}

/// A received message, or `None` (logged) when its payload did not decode: the task goes on
/// without it, and the log says what was passed over.
fn readable<B>(r: Result<Received<B>, sarp_wire::codec::DecodeError>) -> Option<Received<B>> {
    r.map_err(|e| tracing::warn!("a message the task's driver cannot read: {e}"))
        .ok()
}

/// Assigns `spec` on the bus and follows it to its end: every command becomes a [`StepRow`]
/// (`on_row`), and `failed` is asked after each message whether a process it watches has
/// stopped (its name ends the task with an error). The services and robots must be up.
///
/// A policy that comes up after the assignment went out (it was down, restarting) never heard
/// of the task, and the end of a task published while the router was down never comes: the
/// assignment is sent again whenever a policy's token appears (a policy, or this client,
/// reconnected), and when nothing of the task has been heard for [`TASK_QUIET`] (a running
/// task's policy sends a late command again every 2 s). The policy starts a task once and
/// answers a repeated assignment of a task that ended with its end again; a robot answers a
/// repeated assignment before any command with its first observation again. An undisturbed
/// task sends it once.
pub async fn drive_task(
    hub: &Bus,
    spec: &TaskSpec,
    timeout: Duration,
    on_row: impl FnMut(&StepRow),
    failed: impl Fn() -> Option<String>,
) -> anyhow::Result<TaskRun> {
    let keys = hub.keys().clone();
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
    let policies = hub
        .subscribe_liveliness(&keys.service_alive("policy", "*"), false)
        .await?;
    let assign = || async {
        hub.put(&keys.tasks(), TaskEvent::Assigned(spec.clone()))
            .await
    };
    assign().await?;

    let mut follow = Follow::new(spec.task_id.clone(), on_row);
    let deadline = tokio::time::Instant::now() + timeout;
    let mut heard = tokio::time::Instant::now();
    let outcome: TaskOutcome = loop {
        tokio::select! {
            biased;
            o = observations.recv() => {
                if readable(o?).is_some_and(|r| follow.observation(r)) {
                    heard = tokio::time::Instant::now();
                }
            }
            c = commands.recv() => {
                if readable(c?).is_some_and(|r| follow.command(r)) {
                    heard = tokio::time::Instant::now();
                }
            }
            e = events.recv() => {
                // One key carries every task's events.
                match readable(e?).map(|r| r.envelope.body) {
                    Some(TaskEvent::Ended(o)) if o.task_id == spec.task_id => break o,
                    Some(TaskEvent::RobotLost { task_id, robot_id }) if task_id == spec.task_id => {
                        follow.lost.push(robot_id)
                    }
                    _ => {}
                }
            }
            p = policies.recv() => {
                if p?.alive {
                    assign().await?;
                }
            }
            _ = tokio::time::sleep_until(heard + TASK_QUIET) => {
                heard = tokio::time::Instant::now();
                assign().await?;
            }
            _ = tokio::time::sleep_until(deadline) => bail!("the search did not end within {timeout:?}"),
        }
        follow.emit_ready();
        if let Some(failed) = failed() {
            bail!("{failed} stopped during the search");
        }
    };
    follow.last_observations(&observations).await?;
    Ok(follow.finish(outcome))
}
