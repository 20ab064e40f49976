//! The policy's core: every decision the service makes about messages, without I/O. It takes
//! the time and one event (a task event, an observation, inference's reply, a graph delta, a
//! robot's liveliness, a solved plan, a timer) and returns what to do ([`Output`]): commands
//! and requests to publish, task events, solves to run, journal lines to write, notes for the
//! counters and the log. The adapter (`policy::run`) only connects it to the bus; a simulated
//! network can drive it just as well.
//!
//! What it decides, beyond each task's rounds (`crate::task`):
//! - an assignment starts a task once: a repeated one is counted, and answered with the task's
//!   end again when it has ended (the first end went while the router was down);
//! - observations of a task not yet assigned wait for it (a task's robots' first observations
//!   race its assignment), bounded per task and in the number of tasks;
//! - observations of an ended task are counted as late and dropped;
//! - a robot of a running task whose liveliness token goes is lost unless the token comes back
//!   within `robot_lost_grace_ms` (a router restart takes every token away for a moment);
//! - which graph version a task asks inference for: the last one fusion announced, also an
//!   older one after fusion restarted (it lost what it never stored).

use crate::journal::{Header, Resumed, RoundRecord};
use crate::plan::{PlanRequest, TaskMap};
use crate::task::{Ended, Env, Input, TaskRun};
use crate::{PolicyError, PolicySettings};
use sarp_agent::Method;
use sarp_bus::core::{Note, Now};
use sarp_wire::keys::Keys;
use sarp_wire::{
    Command, GraphDelta, LikelihoodReply, LikelihoodRequest, Observation, Rejection, TaskEvent,
    TaskOutcome, TaskSpec,
};
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::path::PathBuf;
use std::time::Duration;

/// How many ended tasks the policy remembers (to drop their late observations, and to answer a
/// repeated assignment with the task's end again), and how many not-yet-assigned tasks it
/// buffers observations for.
pub const ENDED_TASKS_KEPT: usize = 1_000;
pub const EARLY_TASKS_KEPT: usize = 64;
/// How many observations of one not-yet-assigned task it keeps (a task's robots' step-0
/// observations are what races its assignment).
pub const EARLY_OBSERVATIONS_KEPT: usize = 1_024;

/// What the core asks its adapter to do, in this order.
#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    /// Publish on the robot's command key.
    Command(Command),
    /// Publish on the tasks key (a robot lost, a task's end).
    Task(TaskEvent),
    /// Publish on inference's request key.
    Request(LikelihoodRequest),
    /// Solve this task's plan and hand it to [`PolicyCore::on_planned`].
    Solve(PlanRequest),
    /// A task journal's line (only with a state directory).
    Journal {
        task_id: String,
        op: JournalOp,
    },
    Note(Note),
}

/// What to do to a task's journal (`crate::journal`).
#[derive(Debug, Clone, PartialEq)]
pub enum JournalOp {
    /// A new journal in the state directory with this first line.
    Create(Box<Header>),
    /// Go on writing the journal a resumed task was read from.
    Reopen(PathBuf),
    /// A round, written before its commands go out.
    Round(Box<RoundRecord>),
    /// The task ended so (whatever ended it): the end goes to the state directory's record of
    /// ended tasks (`journal::ENDED`), so that a restarted policy answers a repeated
    /// assignment of it with its end instead of starting it again; then its journal goes.
    Finish(Box<TaskOutcome>),
}

/// What the policy knows about fusion's progress: the graph version (which images it holds is
/// inference's to know: a request names them).
#[derive(Debug, Clone, Default)]
pub struct Fused {
    pub version: u64,
}

impl Fused {
    pub fn record(&mut self, d: &GraphDelta) {
        if d.is_announcement() {
            // Graph fusion restarted at this version (`GraphDelta::announcement`): it is the
            // truth, also when older than what we saw (it lost state it never stored).
            self.version = d.version;
            return;
        }
        self.version = self.version.max(d.version);
    }
}

/// What every task reads of the service and none changes.
struct Shared {
    settings: PolicySettings,
    method: Method,
    keys: Keys,
}

impl Shared {
    fn env(&self, fused: &Fused) -> Env<'_> {
        Env {
            settings: &self.settings,
            method: self.method,
            keys: &self.keys,
            graph_version: fused.version,
        }
    }
}

/// The policy service's state and decisions.
pub struct PolicyCore {
    shared: Shared,
    running: BTreeMap<String, TaskRun>,
    early: HashMap<String, Vec<Observation>>,
    early_order: VecDeque<String>,
    ended: VecDeque<TaskOutcome>,
    /// Robots of running tasks whose token went, and when they count as lost.
    missing: BTreeMap<String, Now>,
    fused: Fused,
}

impl PolicyCore {
    /// A core with these settings (refused when they name an unknown method, coordination,
    /// first look or turn order), on the fleet's keys.
    pub fn new(settings: PolicySettings, keys: Keys) -> Result<Self, PolicyError> {
        let method = settings.method()?;
        settings.coordination()?;
        settings.first_look()?;
        settings.turn_order()?;
        Ok(Self {
            shared: Shared {
                settings,
                method,
                keys,
            },
            running: BTreeMap::new(),
            early: HashMap::new(),
            early_order: VecDeque::new(),
            ended: VecDeque::new(),
            missing: BTreeMap::new(),
            fused: Fused::default(),
        })
    }

    pub fn method(&self) -> Method {
        self.shared.method
    }

    /// The tasks running now, by id.
    pub fn running(&self) -> impl Iterator<Item = &str> {
        self.running.keys().map(String::as_str)
    }

    /// The graph version a task would ask inference for now.
    pub fn graph_version(&self) -> u64 {
        self.fused.version
    }

    /// When the core next needs [`PolicyCore::on_timer`]: a task's wait, a missing robot's
    /// grace.
    pub fn next_deadline(&self) -> Option<Now> {
        let tasks = self.running.values().filter_map(TaskRun::deadline);
        tasks.chain(self.missing.values().copied()).min()
    }

    /// Tasks a policy before this one saw end (`journal::ended`, oldest first): a repeated
    /// assignment of one is answered with its end.
    pub fn remember_ended(&mut self, ended: Vec<TaskOutcome>) {
        for o in ended {
            self.remember_end(o);
        }
    }

    /// A task a policy before this one was running, read back from its journal.
    pub fn resume(&mut self, now: Now, path: PathBuf, resumed: Resumed) -> Vec<Output> {
        let mut out = Vec::new();
        let spec = resumed.header.spec.clone();
        if self.running.contains_key(&spec.task_id) {
            return out;
        }
        out.push(Output::Note(Note::info(format!(
            "resuming task {} from its journal ({} rounds)",
            spec.task_id,
            resumed.rounds.len()
        ))));
        out.push(Output::Note(Note::count("tasks_resumed")));
        self.begin(now, spec, Some((path, resumed)), &mut out);
        out
    }

    /// The check of an observation that needs the core's state, for the adapter's admission
    /// (`Counters::admit_with`): another robot's observation on a robot's key is refused there;
    /// one of a running task from a robot not in it here, and a flood of observations of a task
    /// never assigned by the bound on what is kept for it.
    pub fn check_observation(&self, o: &Observation) -> Result<(), Rejection> {
        match self.running.get(&o.task_id) {
            Some(run) if !run.robots().contains(&o.robot_id) => {
                Err(Rejection::UnknownRobot(o.robot_id.clone()))
            }
            None if self
                .early
                .get(&o.task_id)
                .is_some_and(|e| e.len() >= EARLY_OBSERVATIONS_KEPT) =>
            {
                Err(Rejection::Overloaded(
                    "the observations of a task not yet assigned",
                ))
            }
            _ => Ok(()),
        }
    }

    /// A message on the tasks key.
    pub fn on_task_event(&mut self, now: Now, event: TaskEvent) -> Vec<Output> {
        let mut out = Vec::new();
        match event {
            // An assignment comes again while its sender has seen no command of the task
            // (`sarp_system::drive_task`): one task, started once.
            TaskEvent::Assigned(spec)
                if !self.running.contains_key(&spec.task_id) && !self.has_ended(&spec.task_id) =>
            {
                self.begin(now, spec, None, &mut out);
            }
            TaskEvent::Assigned(spec) => {
                out.push(Output::Note(Note::count("assignments_repeated")));
                // Whoever assigns it again has not heard of its end: that end went while the
                // router was down (puts are not queued). Say it again.
                if let Some(o) = self.ended.iter().find(|o| o.task_id == spec.task_id) {
                    out.push(Output::Note(Note::info(format!(
                        "a repeated assignment of ended task {}: its end sent again",
                        o.task_id
                    ))));
                    out.push(Output::Task(TaskEvent::Ended(o.clone())));
                    out.push(Output::Note(Note::count("ends_resent")));
                }
            }
            TaskEvent::RobotLost { .. } => {}
            TaskEvent::Ended(o) => {
                self.running.remove(&o.task_id);
                self.early.remove(&o.task_id);
                self.remember_end(o);
            }
        }
        out
    }

    /// An observation that passed admission ([`PolicyCore::check_observation`]).
    pub fn on_observation(&mut self, now: Now, o: Observation) -> Vec<Output> {
        let mut out = Vec::new();
        if self.running.contains_key(&o.task_id) {
            let task = o.task_id.clone();
            self.deliver(now, &task, Input::Observation(o), &mut out);
        } else if self.has_ended(&o.task_id) {
            out.push(Output::Note(Note::count("late_observations")));
        } else {
            self.keep_early(o, &mut out);
        }
        out
    }

    /// Inference's reply.
    pub fn on_reply(&mut self, now: Now, r: LikelihoodReply) -> Vec<Output> {
        let mut out = Vec::new();
        let task = r.task_id.clone();
        self.deliver(now, &task, Input::Reply(r), &mut out);
        out
    }

    /// A graph delta (or fusion's announcement of its version).
    pub fn on_delta(&mut self, _now: Now, d: &GraphDelta) {
        self.fused.record(d);
    }

    /// A robot's liveliness token appeared (`alive`) or went.
    pub fn on_liveliness(&mut self, now: Now, robot: &str, alive: bool) -> Vec<Output> {
        let mut out = Vec::new();
        if alive {
            if self.missing.remove(robot).is_some() {
                out.push(Output::Note(Note::info(format!(
                    "robot {robot}: liveliness back within the grace period"
                ))));
                out.push(Output::Note(Note::count("robots_returned")));
            }
        } else if self
            .running
            .values()
            .any(|t| t.robots().iter().any(|r| r == robot))
        {
            // Only a robot of a running task is news; one leaving after its task ended (a
            // normal shutdown) is not. It is lost unless its token comes back within the grace
            // period (a router restart, a link that recovers).
            let grace = Duration::from_millis(self.shared.settings.robot_lost_grace_ms);
            self.missing.entry(robot.to_owned()).or_insert(now + grace);
        }
        out
    }

    /// A task's plan is solved (or its solve failed: the task fails).
    pub fn on_planned(
        &mut self,
        now: Now,
        task_id: &str,
        planned: Result<TaskMap, PolicyError>,
    ) -> Vec<Output> {
        let mut out = Vec::new();
        let env = self.shared.env(&self.fused);
        let Some(run) = self.running.get_mut(task_id) else {
            return out;
        };
        let result = match planned {
            Ok(map) => run.on_planned(&env, now, map, &mut out),
            Err(e) => Err(e),
        };
        self.settle(task_id, result, &mut out);
        out
    }

    /// What is due at `now`: tasks' waits whose time is up, commands to send again, robots
    /// whose grace is over.
    pub fn on_timer(&mut self, now: Now) -> Vec<Output> {
        let mut out = Vec::new();
        let due: Vec<String> = self
            .running
            .iter()
            .filter(|(_, t)| t.deadline().is_some_and(|d| d <= now))
            .map(|(id, _)| id.clone())
            .collect();
        for id in due {
            let env = self.shared.env(&self.fused);
            if let Some(run) = self.running.get_mut(&id) {
                let result = run.on_timer(&env, now, &mut out);
                self.settle(&id, result, &mut out);
            }
        }
        let gone: Vec<String> = self
            .missing
            .iter()
            .filter(|(_, t)| **t <= now)
            .map(|(r, _)| r.clone())
            .collect();
        for robot in gone {
            self.missing.remove(&robot);
            let tasks: Vec<String> = self
                .running
                .iter()
                .filter(|(_, t)| t.robots().contains(&robot))
                .map(|(id, _)| id.clone())
                .collect();
            for id in tasks {
                out.push(Output::Note(Note::warn(format!(
                    "robot {robot}: liveliness lost during task {id}"
                ))));
                self.deliver(now, &id, Input::Lost(robot.clone()), &mut out);
            }
        }
        out
    }

    fn has_ended(&self, task: &str) -> bool {
        self.ended.iter().any(|o| o.task_id == task)
    }

    /// A task starts: its solve is asked for, and what it was sent before it was assigned is
    /// its first input.
    fn begin(
        &mut self,
        now: Now,
        spec: TaskSpec,
        resume: Option<(PathBuf, Resumed)>,
        out: &mut Vec<Output>,
    ) {
        let id = spec.task_id.clone();
        // The graph the fleet held when the task was assigned (before its own images).
        match TaskRun::new(spec, self.fused.version, resume) {
            Ok((run, solve)) => {
                out.push(Output::Solve(solve));
                self.running.insert(id.clone(), run);
                for o in self.early.remove(&id).unwrap_or_default() {
                    self.deliver(now, &id, Input::Observation(o), out);
                }
            }
            Err(e) => self.end(failed(&id, &e), out),
        }
    }

    fn deliver(&mut self, now: Now, task: &str, input: Input, out: &mut Vec<Output>) {
        let env = self.shared.env(&self.fused);
        let Some(run) = self.running.get_mut(task) else {
            return;
        };
        let result = run.on_input(&env, now, input, out);
        self.settle(task, result, out);
    }

    /// A task's call returned: an outcome or an error ends it.
    fn settle(&mut self, task: &str, result: Ended, out: &mut Vec<Output>) {
        let outcome = match result {
            Ok(None) => return,
            Ok(Some(o)) => o,
            Err(e) => failed(task, &e),
        };
        self.end(outcome, out);
    }

    fn end(&mut self, outcome: TaskOutcome, out: &mut Vec<Output>) {
        self.running.remove(&outcome.task_id);
        if outcome.reason.starts_with("failed: ") {
            out.push(Output::Note(Note::error(format!(
                "task {} {}",
                outcome.task_id, outcome.reason
            ))));
        }
        out.push(Output::Note(Note::info(format!(
            "task {} ended: reported {:?}, cost {}, steps {}, reason {}",
            outcome.task_id,
            outcome.reported_location,
            outcome.total_cost,
            outcome.steps,
            outcome.reason
        ))));
        if self.shared.settings.state_dir.is_some() {
            out.push(Output::Journal {
                task_id: outcome.task_id.clone(),
                op: JournalOp::Finish(Box::new(outcome.clone())),
            });
        }
        out.push(Output::Task(TaskEvent::Ended(outcome.clone())));
        out.push(Output::Note(Note::count("tasks_ended")));
        self.remember_end(outcome);
    }

    fn remember_end(&mut self, o: TaskOutcome) {
        if self.has_ended(&o.task_id) {
            return;
        }
        self.ended.push_back(o);
        if self.ended.len() > ENDED_TASKS_KEPT {
            self.ended.pop_front();
        }
    }

    /// An observation of a task not yet assigned waits for its assignment.
    fn keep_early(&mut self, o: Observation, out: &mut Vec<Output>) {
        if !self.early.contains_key(&o.task_id) {
            self.early_order.push_back(o.task_id.clone());
            while self.early_order.len() > EARLY_TASKS_KEPT {
                if let Some(old) = self.early_order.pop_front() {
                    if self.early.remove(&old).is_some() {
                        out.push(Output::Note(Note::warn(format!(
                            "observations of task {old}, never assigned, dropped"
                        ))));
                    }
                }
            }
        }
        self.early.entry(o.task_id.clone()).or_default().push(o);
    }
}

/// The end of a task that could not go on.
fn failed(task: &str, e: &PolicyError) -> TaskOutcome {
    TaskOutcome {
        task_id: task.to_owned(),
        reported_location: None,
        total_cost: 0.0,
        steps: 0,
        reason: format!("failed: {e}"),
    }
}

#[cfg(test)]
#[path = "core_tests.rs"]
mod tests;
