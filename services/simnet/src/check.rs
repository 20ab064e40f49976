//! The invariants a run is checked against, as it runs and at its end. Each failure names the
//! seed, the step (the number of the event being handled) and the invariant.

use crate::{Failure, SimReport};
use inference::core::InferenceCore;
use sarp_bus::core::Now;
use sarp_wire::{Command, Observation, TaskOutcome, TaskSpec};
use std::collections::{BTreeMap, BTreeSet};
use std::time::Duration;

/// The invariants' names, as failures give them.
pub mod invariant {
    /// Every assigned task ends: a report, an explicit failure, or all its robots lost.
    pub const TASK_ENDS: &str = "task-ends";
    /// A task ends within its step limit.
    pub const STEP_LIMIT: &str = "step-limit";
    /// No task is started twice by one policy (a restarted one resumes from the journal).
    pub const STARTED_ONCE: &str = "started-once";
    /// Every end said of a task is the same end.
    pub const ONE_END: &str = "one-end";
    /// No robot acts twice on one command: a repeated command is answered with the same
    /// observation.
    pub const ACTS_ONCE: &str = "acts-once";
    /// No command goes to a robot of another task.
    pub const OWN_ROBOTS: &str = "own-robots";
    /// A command of a step, sent again, says the same.
    pub const SAME_COMMAND: &str = "same-command";
    /// The graph version never goes backwards at a follower (inference), fusion's restarts
    /// included.
    pub const VERSIONS_FORWARD: &str = "versions-forward";
    /// A restarted graph fusion comes back at the last version it published.
    pub const FUSION_RESTORES: &str = "fusion-restores";
    /// Faults that lose nothing for good (`FaultKinds::lose_nothing`) change no decision: the
    /// run decides what the same seed decides without faults.
    pub const SAME_DECISIONS: &str = "same-decisions";
    /// Nor do they stall the task: it ends no later than the same seed without faults, plus
    /// what its faults explain (each round's messages at the largest delay, each of the
    /// policy's downtimes and the resend that follows it).
    pub const NO_STALL: &str = "no-stall";
    /// Nor do they change the global graph: once every message is delivered, graph fusion has
    /// fused the same images and, when it fused the same sequence of them, holds as many object
    /// instances as the same seed without faults. Fusion associates detections greedily, one
    /// image at a time, so images fused in another order may legitimately make one instance
    /// more or fewer, and an image the network delivered twice is fused twice (its sightings
    /// counted again): those seeds are counted (`Summary::fused_reordered`,
    /// `Summary::fused_twice`), not failed.
    pub const SAME_INSTANCES: &str = "same-instances";
}

pub(crate) struct Checker {
    spec: TaskSpec,
    /// Per policy incarnation, the tasks it started (solved anew).
    solves: BTreeMap<(u32, String), u32>,
    resumed: BTreeSet<(u32, String)>,
    ends: Vec<TaskOutcome>,
    observations: BTreeMap<(String, u32), Observation>,
    commands: BTreeMap<(String, u32), Command>,
    version: u64,
    failures: Vec<(u64, Now, &'static str, String)>,
    pending: Vec<(&'static str, String)>,
}

impl Checker {
    pub fn new(spec: TaskSpec) -> Self {
        Self {
            spec,
            solves: BTreeMap::new(),
            resumed: BTreeSet::new(),
            ends: Vec::new(),
            observations: BTreeMap::new(),
            commands: BTreeMap::new(),
            version: 0,
            failures: Vec::new(),
            pending: Vec::new(),
        }
    }

    fn fail(&mut self, invariant: &'static str, detail: String) {
        self.pending.push((invariant, detail));
    }

    /// A policy asked for a task's solve: a task starts once per policy, and a restarted
    /// policy solves only what it resumes.
    pub fn solve(&mut self, task: &str, incarnation: u32) {
        let n = self
            .solves
            .entry((incarnation, task.to_owned()))
            .or_default();
        *n += 1;
        let n = *n;
        if n > 1 {
            self.fail(
                invariant::STARTED_ONCE,
                format!("task {task} started {n} times"),
            );
        }
        let resumed = self.resumed.contains(&(incarnation, task.to_owned()));
        if incarnation > 0 && !resumed && self.ends.is_empty() && self.was_started(task) {
            self.fail(
                invariant::STARTED_ONCE,
                format!("task {task} started again by restarted policy {incarnation} without its journal"),
            );
        }
    }

    /// Whether a command of the task went out: from then on the fleet knows the task started.
    fn was_started(&self, _task: &str) -> bool {
        !self.commands.is_empty()
    }

    pub fn resumed(&mut self, task: &str, incarnation: u32) {
        self.resumed.insert((incarnation, task.to_owned()));
    }

    pub fn ended(&mut self, o: &TaskOutcome) {
        if let Some(first) = self.ends.first() {
            if first != o {
                let detail = format!("task {} ended as {first:?} and as {o:?}", o.task_id);
                self.fail(invariant::ONE_END, detail);
            }
        }
        self.ends.push(o.clone());
    }

    pub fn command(&mut self, c: &Command, _incarnation: u32) {
        if c.task_id == self.spec.task_id && !self.spec.robots.contains(&c.robot_id) {
            let detail = format!("command of task {} to robot {}", c.task_id, c.robot_id);
            self.fail(invariant::OWN_ROBOTS, detail);
        }
        let key = (c.robot_id.clone(), c.step);
        match self.commands.get(&key) {
            Some(earlier) if earlier.action != c.action => {
                let detail = format!(
                    "robot {} step {}: {:?} and then {:?}",
                    c.robot_id, c.step, earlier.action, c.action
                );
                self.fail(invariant::SAME_COMMAND, detail);
            }
            Some(_) => {}
            None => {
                self.commands.insert(key, c.clone());
            }
        }
    }

    /// A robot published an observation: one of a step it answered before is the same one.
    pub fn observation(&mut self, o: &Observation) {
        let key = (o.robot_id.clone(), o.step);
        match self.observations.get(&key) {
            Some(earlier) if earlier != o => {
                let seen = |o: &Observation| {
                    format!("at {} ({:?}, cost {})", o.waypoint, o.observation, o.cost)
                };
                let detail = format!(
                    "robot {} acted twice on step {}: {} and {}",
                    o.robot_id,
                    o.step,
                    seen(earlier),
                    seen(o)
                );
                self.fail(invariant::ACTS_ONCE, detail);
            }
            Some(_) => {}
            None => {
                self.observations.insert(key, o.clone());
            }
        }
    }

    /// Graph fusion came back from its state directory at `version`; it had published up to
    /// `published`.
    pub fn fusion_restarted(&mut self, version: u64, published: u64) {
        if version != published {
            let detail = format!(
                "graph fusion came back at version {version}, it had published {published}"
            );
            self.fail(invariant::FUSION_RESTORES, detail);
        }
    }

    /// After each event: what it broke, numbered with the step.
    pub fn after_step(&mut self, step: u64, now: Now, inference: &InferenceCore) {
        let v = inference.follower().graph.version();
        if v < self.version {
            let detail = format!(
                "inference's graph went from version {} to {v}",
                self.version
            );
            self.fail(invariant::VERSIONS_FORWARD, detail);
        }
        self.version = v;
        for (inv, detail) in self.pending.drain(..) {
            self.failures.push((step, now, inv, detail));
        }
    }

    /// The end of the run: the task ended, within its step limit.
    pub fn finish(mut self, seed: u64, step: u64, now: Now, report: &SimReport) -> Vec<Failure> {
        match &report.outcome {
            None => self.failures.push((
                step,
                now,
                invariant::TASK_ENDS,
                format!(
                    "task {} had not ended at {:.1} s",
                    self.spec.task_id,
                    now.as_secs_f64()
                ),
            )),
            Some(o) if o.steps > report.step_limit => self.failures.push((
                step,
                now,
                invariant::STEP_LIMIT,
                format!("{} rounds, the limit is {}", o.steps, report.step_limit),
            )),
            Some(_) => {}
        }
        self.failures
            .into_iter()
            .map(|(step, at, invariant, detail)| Failure {
                seed,
                step,
                at,
                invariant,
                detail,
            })
            .collect()
    }
}

/// A run against the same seed's run without faults: the first decision that differs, or a
/// different end, as a failure.
pub fn same_decisions(run: &SimReport, clean: &SimReport) -> Option<Failure> {
    let (a, b) = (run.trajectory(), clean.trajectory());
    let detail = match a.iter().zip(&b).position(|(x, y)| x != y) {
        Some(i) => Some(format!(
            "decision {i}: {:?}, without faults {:?}",
            a[i], b[i]
        )),
        None if a.len() != b.len() => {
            Some(format!("{} decisions, without faults {}", a.len(), b.len()))
        }
        None if run.outcome != clean.outcome => Some(format!(
            "ended as {:?}, without faults {:?}",
            run.outcome, clean.outcome
        )),
        None => stalled(run, clean),
    }?;
    Some(Failure {
        seed: run.seed,
        step: run.steps,
        at: run.end_time,
        invariant: if detail.starts_with("stalled") {
            invariant::NO_STALL
        } else {
            invariant::SAME_DECISIONS
        },
        detail,
    })
}

/// A run against the same seed's run without faults: other images fused, or, in the same
/// order, another count of object instances in the global graph at the end, as a failure.
pub fn same_instances(run: &SimReport, clean: &SimReport) -> Option<Failure> {
    let (distinct, clean_distinct) = (run.fused_distinct(), clean.fused_distinct());
    let detail = if distinct != clean_distinct {
        format!(
            "graph fusion fused {} distinct images, without faults {} (or other ones)",
            distinct.len(),
            clean_distinct.len()
        )
    } else if run.fused == clean.fused && run.instances != clean.instances {
        format!(
            "graph fusion ends with {:?} instances, without faults {:?}, the same images fused in the same order",
            run.instances, clean.instances
        )
    } else {
        return None;
    };
    Some(Failure {
        seed: run.seed,
        step: run.steps,
        at: run.end_time,
        invariant: invariant::SAME_INSTANCES,
        detail,
    })
}

/// How many messages in a row one round waits for, at most: an observation, a local graph
/// through the relay and fusion to inference, the request and the reply, the command.
const HOPS_PER_ROUND: u32 = 8;
/// After the policy comes back: its resend of the round's commands, and their answers.
const AFTER_A_RESTART: Duration = Duration::from_secs(3);

/// Whether `run` ended later than `clean` by more than its faults explain.
fn stalled(run: &SimReport, clean: &SimReport) -> Option<String> {
    let plan = &run.plan;
    let rounds = run.outcome.as_ref().map_or(run.step_limit, |o| o.steps) + 1;
    let delays = Duration::from_millis(plan.max_delay_ms) * HOPS_PER_ROUND * rounds;
    let restarts: Duration = plan
        .policy_kills
        .iter()
        .map(|(_, down)| *down + AFTER_A_RESTART)
        .sum();
    let (ended, clean_ended) = (run.ended_at?, clean.ended_at?);
    let allowed = clean_ended + delays + restarts;
    (ended > allowed).then(|| {
        format!(
            "stalled: ended at {:.3} s, without faults at {:.3} s, the faults explain {:.3} s more",
            ended.as_secs_f64(),
            clean_ended.as_secs_f64(),
            (delays + restarts).as_secs_f64()
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use sarp_wire::{Action, TargetObservation};

    fn spec() -> TaskSpec {
        TaskSpec {
            task_id: "t".into(),
            scene: "FloorPlan1".into(),
            target: "Mug".into(),
            robots: vec!["r1".into(), "r2".into()],
            start_waypoints: vec![0, 1],
            seed: 1,
        }
    }

    fn observation(step: u32, waypoint: u32) -> Observation {
        Observation {
            task_id: "t".into(),
            robot_id: "r1".into(),
            step,
            action: Some(Action::Go(waypoint)),
            observation: TargetObservation::NotDetected,
            waypoint,
            pose: nalgebra::Isometry3::identity(),
            cost: 1.0,
            local_graph_seq: None,
        }
    }

    fn command(robot: &str, step: u32, to: u32) -> Command {
        Command {
            task_id: "t".into(),
            robot_id: robot.into(),
            step,
            action: Action::Go(to),
            belief: vec![],
            biased: false,
        }
    }

    fn names(c: &mut Checker) -> Vec<&'static str> {
        c.pending.drain(..).map(|(i, _)| i).collect()
    }

    #[test]
    fn each_invariant_fails_on_what_breaks_it() {
        let mut c = Checker::new(spec());
        c.observation(&observation(1, 3));
        c.observation(&observation(1, 3));
        assert!(
            names(&mut c).is_empty(),
            "the same observation again is no failure"
        );
        c.observation(&observation(1, 4));
        assert_eq!(names(&mut c), [invariant::ACTS_ONCE]);

        c.command(&command("r1", 1, 3), 0);
        c.command(&command("r1", 1, 3), 0);
        assert!(names(&mut c).is_empty());
        c.command(&command("r1", 1, 5), 0);
        assert_eq!(names(&mut c), [invariant::SAME_COMMAND]);
        c.command(&command("r9", 1, 5), 0);
        assert_eq!(names(&mut c), [invariant::OWN_ROBOTS]);

        c.solve("t", 0);
        assert!(names(&mut c).is_empty());
        c.solve("t", 0);
        assert_eq!(names(&mut c), [invariant::STARTED_ONCE]);
        // A restarted policy that did not resume the task from its journal starts it again.
        c.solve("t", 1);
        assert_eq!(names(&mut c), [invariant::STARTED_ONCE]);
        c.resumed("t", 2);
        c.solve("t", 2);
        assert!(names(&mut c).is_empty());

        c.fusion_restarted(7, 7);
        assert!(names(&mut c).is_empty());
        c.fusion_restarted(6, 7);
        assert_eq!(names(&mut c), [invariant::FUSION_RESTORES]);
    }
}
