//! The policy service: the bus adapter of `sarp_agent::Task`. It turns each task's robot
//! observations into the agent's round inputs, fetches `lambda` from inference when the round
//! calls for it, and publishes the agent's actions as commands. Every decision about an action
//! is the agent's (see `sarp_agent::task` for the round semantics); every decision about
//! messages is the core's ([`core::PolicyCore`], sans I/O: what to wait for, what to send, when
//! to give up waiting). This file is the adapter: it maps the subscriptions to the core's calls
//! and the core's outputs to the bus, the solve thread and the journal files.
//!
//! A round waits for every active robot's observation of that round. When the agent wants
//! `lambda`, the service asks inference at once, naming the round's images; inference answers
//! once fusion's deltas say it has fused them (each delta names its image's robot and seq), and
//! the service passes the reply to the step; without a reply in time the step runs with no bias
//! (`lambda = 1`), and the `likelihood_timeouts` counter says so. A robot whose liveliness
//! token disappears for longer than `robot_lost_grace_ms` (a router restart takes every token
//! away for a moment), or that stays silent past a timeout, is announced with
//! `TaskEvent::RobotLost`; the task goes on with the others. While a round waits for a robot's
//! observation, the robot's command is sent again every `command_resend_ms`
//! (`commands_resent`), so a command or an observation lost while the router was down does not
//! stall the task.

pub mod core;
pub mod journal;
pub mod plan;
mod round;
mod settings;
pub mod solve;
mod state;
mod task;

pub use settings::{Maps, PolicyError, PolicySettings};

use crate::core::{JournalOp, Output, PolicyCore};
use crate::plan::{PlanRequest, TaskMap};
use journal::Journal;
use sarp_bus::core::Clock;
use sarp_bus::service::ServiceContext;
use sarp_wire::{GraphDelta, LikelihoodReply, Observation, TaskEvent};
use std::collections::HashMap;
use tokio::sync::mpsc;

/// A solved plan on its way back from the solve thread.
type Planned = (String, Result<TaskMap, PolicyError>);

/// What the adapter holds besides the core: the bus, the maps the solves need, the open
/// journals.
struct Adapter {
    ctx: ServiceContext,
    maps: Maps,
    state_dir: Option<std::path::PathBuf>,
    journals: HashMap<String, Journal>,
    planned: mpsc::UnboundedSender<Planned>,
}

impl Adapter {
    /// Carries out the core's outputs in their order.
    async fn apply(&mut self, outputs: Vec<Output>) {
        for output in outputs {
            self.apply_one(output).await;
        }
    }

    async fn apply_one(&mut self, output: Output) {
        let keys = self.ctx.bus.keys();
        let put = match output {
            Output::Command(c) => {
                self.ctx.counters.published();
                self.ctx.bus.put(&keys.command(&c.robot_id), c).await.err()
            }
            Output::Request(r) => {
                self.ctx.counters.published();
                self.ctx.bus.put(&keys.likelihood_requests(), r).await.err()
            }
            Output::Task(e) => self.ctx.bus.put(&keys.tasks(), e).await.err(),
            Output::Solve(request) => {
                self.solve(request);
                None
            }
            Output::Journal { task_id, op } => {
                self.journal(task_id, op);
                None
            }
            Output::Note(n) => {
                n.record(&self.ctx.counters);
                None
            }
        };
        if let Some(e) = put {
            tracing::warn!("cannot publish: {e}");
        }
    }

    /// A task's solve on a low-priority thread of its own; the plan comes back to the loop.
    fn solve(&self, request: PlanRequest) {
        let (maps, tx) = (self.maps.clone(), self.planned.clone());
        tokio::spawn(async move {
            let task = request.task_id.clone();
            let solved = solve::in_background(move || request.solve(&maps)).await;
            let planned = solved.unwrap_or_else(|source| {
                Err(PolicyError::Solver {
                    task: task.clone(),
                    source,
                })
            });
            let _ = tx.send((task, planned));
        });
    }

    /// A journal line; a journal that cannot be written is dropped (reported and counted) and
    /// the task goes on without one.
    fn journal(&mut self, task: String, op: JournalOp) {
        let result = match (op, &self.state_dir) {
            (JournalOp::Create(header), Some(dir)) => {
                Journal::create(dir, &header).map(|j| drop(self.journals.insert(task.clone(), j)))
            }
            (JournalOp::Create(_), None) => Ok(()),
            (JournalOp::Reopen(path), _) => {
                Journal::reopen(&path).map(|j| drop(self.journals.insert(task.clone(), j)))
            }
            (JournalOp::Round(record), _) => match self.journals.get_mut(&task) {
                Some(j) => j.round(&record),
                None => Ok(()),
            },
            (JournalOp::Finish(outcome), dir) => {
                let recorded = dir
                    .as_deref()
                    .map_or(Ok(()), |d| journal::record_end(d, &outcome));
                recorded.and_then(|()| match self.journals.remove(&task) {
                    Some(j) => j.finish(),
                    None => Ok(()),
                })
            }
        };
        if let Err(e) = result {
            self.journals.remove(&task);
            tracing::warn!(task, "{e}; the task goes on without a journal");
            self.ctx.counters.add_extra("journal_errors", 1.0);
        }
    }
}

/// Runs the policy service until the shutdown fires.
pub async fn run(
    ctx: ServiceContext,
    maps: Maps,
    settings: PolicySettings,
) -> Result<(), PolicyError> {
    let mut core = PolicyCore::new(settings.clone(), ctx.bus.keys().clone())?;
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
    let clock = Clock::start();
    let (planned_tx, mut planned) = mpsc::unbounded_channel::<Planned>();
    let mut adapter = Adapter {
        ctx: ctx.clone(),
        maps,
        state_dir: settings.state_dir.clone(),
        journals: HashMap::new(),
        planned: planned_tx,
    };
    // The tasks a policy before this one saw end, and those it was running.
    let out = state::restore(&ctx, &settings, &mut core, clock.now());
    adapter.apply(out).await;
    tracing::info!(method = core.method().as_str(), "policy up");
    loop {
        let deadline = core.next_deadline();
        let out = tokio::select! {
            msg = tasks.recv() => {
                let Ok(msg) = msg else { break };
                let Some(r) = ctx.counters.admit(msg) else { continue };
                core.on_task_event(clock.now(), r.envelope.body)
            }
            msg = observations.recv() => {
                let Ok(msg) = msg else { break };
                let Some(r) = ctx.counters.admit_with(msg, |r| core.check_observation(&r.envelope.body)) else { continue };
                core.on_observation(clock.now(), r.envelope.body)
            }
            msg = replies.recv() => {
                let Ok(msg) = msg else { break };
                let Some(r) = ctx.counters.admit(msg) else { continue };
                core.on_reply(clock.now(), r.envelope.body)
            }
            msg = deltas.recv() => {
                let Ok(msg) = msg else { break };
                let Some(r) = ctx.counters.admit(msg) else { continue };
                core.on_delta(clock.now(), &r.envelope.body);
                continue;
            }
            change = alive.recv() => {
                let Ok(change) = change else { break };
                let Some(robot) = keys.robot_of(&change.key) else { continue };
                core.on_liveliness(clock.now(), robot, change.alive)
            }
            Some((task, plan)) = planned.recv() => core.on_planned(clock.now(), &task, plan),
            _ = clock.sleep_until(deadline) => core.on_timer(clock.now()),
            _ = ctx.shutdown.wait() => break,
        };
        adapter.apply(out).await;
    }
    // The last status goes out before the token goes.
    presence.close().await;
    Ok(())
}
