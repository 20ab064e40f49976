//! One search task: a target, a map, K robots and their positions, one shared belief, and the
//! round step of Algorithm 1 for all of them.
//!
//! # Rounds
//!
//! A task proceeds in rounds so that it is deterministic whatever the order in which the
//! robots' messages arrive. Round 0 is every robot's first image where it starts; round k > 0
//! is the outcome of the actions of round k - 1. [`Task::step`] takes a round's observations
//! and applies them in a fixed order: robots whose detector saw nothing first, then those that
//! detected the target, each in task order. Bayes updates commute, and Algorithm 1 sets `b'`
//! from the last update, so a detection's context bias is never overwritten by a later miss of
//! the same round. Then it decides every active robot's next action (in task order, or with
//! sequential coordination the most promising robot first); the first robot whose action
//! reports ends the task.
//!
//! # Team coordination
//!
//! Robots on one task share one belief. With [`Coordination::Sequential`] (the default) they
//! choose in turn, each on the belief as it will be after the robots before it have looked
//! where they are going and missed: the mass at each earlier robot's destination is scaled by
//! `1 - TPR` and the belief renormalised before the next robot chooses (`docs/design.md` §8).
//! Robots so spread out instead of piling on one waypoint.
//!
//! The turns go to the most promising robot first ([`TurnOrder::Mass`]): every robot still to
//! choose proposes its action on the belief as planned so far, and the one whose proposal is
//! worth most ([`turn_worth`]: a report, else the mass at its destination; of equal worth the
//! robot nearer its destination, then the lower task index) takes its turn; the others
//! propose again on the belief after its planned miss. A robot that has just detected the
//! target and looks again there so decides first, on the belief as it is, and the others plan
//! around that look rather than the other way round (chosen on training houses,
//! `docs/results.md`). A round costs `K (K + 1) / 2` policy evaluations instead of `K`.
//! [`TurnOrder::Task`] (robot 0 first) is the earlier rule, kept for comparison.
//!
//! When a robot's policy still picks a waypoint an earlier robot of the round goes to, and
//! another waypoint holds at least [`SPREAD_MASS`] of the belief, the robot heads there
//! instead ([`spread`]): two robots never look at the same place while the belief points
//! elsewhere too. [`Coordination::None`] (every robot on the same `b'`) is the baseline.
//!
//! # The first look
//!
//! Round 0 is every robot's first image where it starts. The paper's POMDP loop acts before it
//! observes, so with [`FirstLook::Skip`] (what Table I and H-2 reproduce) round 0 only places
//! the robots. With [`FirstLook::Use`] (the default) each robot's first image is a look at its
//! start like any other: Bayes on `b`, and on a detection the context bias, before anyone
//! decides. A team of K robots so starts with K looks, not none.
//!
//! # The step limit
//!
//! A task that has not reported after [`step_limit`] rounds ends unreported: it failed, with
//! the cost spent so far.

use crate::agent::{Agent, Method};
use crate::belief::Belief;
use crate::error::AgentError;
use crate::plan::Plan;
use sarp_pomdp::target_search::SearchAction;
use std::sync::Arc;

/// The step limit of a map with `n` waypoints: `4 n + 10` rounds.
pub fn step_limit(n: usize) -> usize {
    4 * n + 10
}

/// How the robots of one task share the decision (serialised as its `as_str` spelling).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum Coordination {
    /// Every robot decides on the same `b'`.
    None,
    /// Robots decide in turn, each on `b'` after the earlier robots' looks (and misses).
    #[default]
    Sequential,
}

impl Coordination {
    pub const ALL: [Coordination; 2] = [Coordination::None, Coordination::Sequential];

    pub fn as_str(self) -> &'static str {
        match self {
            Coordination::None => "none",
            Coordination::Sequential => "sequential",
        }
    }
}

impl std::str::FromStr for Coordination {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|c| c.as_str() == s)
            .ok_or_else(|| format!("unknown coordination {s:?}; expected none or sequential"))
    }
}

/// Whether the robots' first images (round 0, where they start) update the belief
/// (serialised as its `as_str` spelling).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum FirstLook {
    /// The paper's loop: act, then observe; round 0 only places the robots.
    Skip,
    /// Every image counts, the first one too.
    #[default]
    Use,
}

impl FirstLook {
    pub const ALL: [FirstLook; 2] = [FirstLook::Skip, FirstLook::Use];

    pub fn as_str(self) -> &'static str {
        match self {
            FirstLook::Skip => "skip",
            FirstLook::Use => "use",
        }
    }
}

impl std::str::FromStr for FirstLook {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|c| c.as_str() == s)
            .ok_or_else(|| format!("unknown first look {s:?}; expected use or skip"))
    }
}

/// In which order the robots of a round take their turns under
/// [`Coordination::Sequential`] (serialised as its `as_str` spelling).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum TurnOrder {
    /// In task order (robot 0 first): the earlier rule, kept for comparison.
    Task,
    /// The most promising robot first ([`turn_worth`], see the module doc).
    #[default]
    Mass,
}

impl TurnOrder {
    pub const ALL: [TurnOrder; 2] = [TurnOrder::Task, TurnOrder::Mass];

    pub fn as_str(self) -> &'static str {
        match self {
            TurnOrder::Task => "task",
            TurnOrder::Mass => "mass",
        }
    }
}

impl std::str::FromStr for TurnOrder {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|c| c.as_str() == s)
            .ok_or_else(|| format!("unknown turn order {s:?}; expected mass or task"))
    }
}

/// `b` after a look at waypoint `j` that missed: mass there scaled by `1 - tpr`, renormalised.
pub fn after_a_miss(b: &[f64], j: usize, tpr: f64) -> Vec<f64> {
    let mut out = b.to_vec();
    if let Some(x) = out.get_mut(j) {
        *x *= (1.0 - tpr).clamp(0.0, 1.0);
    }
    let sum: f64 = out.iter().sum();
    if sum > 0.0 {
        for x in &mut out {
            *x /= sum;
        }
        out
    } else {
        b.to_vec()
    }
}

/// The share of the belief a waypoint must hold for a robot to be sent there rather than
/// where an earlier robot of the round is going (see [`spread`]).
pub const SPREAD_MASS: f64 = 0.1;

/// Where a robot goes instead of a waypoint an earlier robot of the round already goes to:
/// towards the unclaimed waypoint with the most mass per cost among those holding at least
/// [`SPREAD_MASS`] of `acting`, by a first move no earlier robot takes. `None` (keep the
/// policy's choice) when no such waypoint or move exists.
pub fn spread(plan: &dyn Plan, acting: &[f64], at: usize, claimed: &[usize]) -> Option<usize> {
    let p = plan.params();
    let total: f64 = acting.iter().sum();
    if total <= 0.0 {
        return None;
    }
    let cost = |w: usize| p.move_cost * plan.distance_m(at, w) / p.unit_distance + p.stay_cost;
    let goal = (0..acting.len())
        .filter(|w| !claimed.contains(w) && acting[*w] >= SPREAD_MASS * total)
        .max_by(|&a, &b| {
            (acting[a] / cost(a))
                .total_cmp(&(acting[b] / cost(b)))
                .then(b.cmp(&a))
        })?;
    plan.toward(at, goal, claimed)
}

/// How much a robot's proposed action is worth taking first in a round of sequential
/// coordination: a report ends the task, so it comes first; a look is worth the mass of
/// `acting` at its destination (the chance that this round's look there finds the target);
/// a destination an earlier robot of the round already claimed is worth least, since the
/// spread rule will move that robot anyway.
pub fn turn_worth(action: SearchAction, acting: &[f64], claimed: &[usize]) -> f64 {
    match action {
        SearchAction::Report(_) => f64::INFINITY,
        SearchAction::Go(j) if claimed.contains(&j) => -1.0,
        SearchAction::Go(j) => acting.get(j).copied().unwrap_or(0.0),
    }
}

/// What one robot reports after a round: the outcome of its last action.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotObservation {
    /// The robot's index in the task.
    pub robot: usize,
    /// The `go_j` it executed (`None` in round 0).
    pub action: Option<usize>,
    /// Where it is now.
    pub waypoint: usize,
    /// Whether its detector saw the target in that waypoint's region.
    pub detected: bool,
    /// The cost of the action (the model's reward, negated).
    pub cost: f64,
}

/// Why a task ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EndReason {
    Reported,
    StepLimit,
    NoRobotsLeft,
}

impl EndReason {
    /// The reason as the `TaskOutcome` message spells it.
    pub fn as_str(self) -> &'static str {
        match self {
            EndReason::Reported => "reported",
            EndReason::StepLimit => "step limit",
            EndReason::NoRobotsLeft => "no robots left",
        }
    }
}

/// The end of a task.
#[derive(Debug, Clone, PartialEq)]
pub struct TaskEnd {
    /// The waypoint reported as the target's, if any.
    pub reported: Option<usize>,
    /// The robot that reported.
    pub reporter: Option<usize>,
    pub reason: EndReason,
    /// Rounds decided.
    pub rounds: u32,
    /// Total cost of every robot's actions.
    pub cost: f64,
}

/// What a round's step decided.
#[derive(Debug, Clone, PartialEq)]
pub struct StepOutcome {
    /// The next action of each active robot (robot index, action); when a robot reports, only
    /// its report.
    pub commands: Vec<(usize, SearchAction)>,
    /// Set when the task is over.
    pub end: Option<TaskEnd>,
    /// Whether context biased `b'` in this round.
    pub biased: bool,
}

/// The decision of one step, for callers that only want to know whether to go on.
pub type Decision = StepOutcome;

/// One task's state.
pub struct Task {
    agent: Box<dyn Agent>,
    plan: Arc<dyn Plan>,
    active: Vec<bool>,
    at: Vec<usize>,
    round: u32,
    max_rounds: u32,
    cost: f64,
    ended: bool,
    coordination: Coordination,
    first_look: FirstLook,
    turn_order: TurnOrder,
}

impl Task {
    /// A task for robots starting at `starts` (one per robot, in task order), planned with
    /// `plan` (a solved POMDP, or a building's hierarchical plan). `max_rounds: None` is
    /// [`step_limit`].
    pub fn new(
        agent: Box<dyn Agent>,
        plan: Arc<dyn Plan>,
        starts: &[usize],
        max_rounds: Option<u32>,
    ) -> Result<Self, AgentError> {
        let n = plan.len();
        if starts.is_empty() {
            return Err(AgentError::Robots {
                robots: 0,
                starts: 0,
            });
        }
        if let Some(&s) = starts.iter().find(|&&s| s >= n) {
            return Err(AgentError::Waypoint {
                waypoint: s,
                waypoints: n,
            });
        }
        Ok(Self {
            agent,
            plan,
            active: vec![true; starts.len()],
            at: starts.to_vec(),
            round: 0,
            max_rounds: max_rounds.unwrap_or(step_limit(n) as u32),
            cost: 0.0,
            ended: false,
            coordination: Coordination::default(),
            first_look: FirstLook::default(),
            turn_order: TurnOrder::default(),
        })
    }

    /// Sets how the robots share the decision (default [`Coordination::Sequential`]).
    pub fn with_coordination(mut self, coordination: Coordination) -> Self {
        self.coordination = coordination;
        self
    }

    pub fn coordination(&self) -> Coordination {
        self.coordination
    }

    /// Sets whether round 0's images update the belief (default [`FirstLook::Use`]).
    pub fn with_first_look(mut self, first_look: FirstLook) -> Self {
        self.first_look = first_look;
        self
    }

    pub fn first_look(&self) -> FirstLook {
        self.first_look
    }

    /// Sets the order of the robots' turns under sequential coordination (default
    /// [`TurnOrder::Mass`]).
    pub fn with_turn_order(mut self, turn_order: TurnOrder) -> Self {
        self.turn_order = turn_order;
        self
    }

    pub fn turn_order(&self) -> TurnOrder {
        self.turn_order
    }

    /// Whether the observations of the round [`Task::step`] takes next update the belief.
    fn observes(&self) -> bool {
        self.round > 0 || self.first_look == FirstLook::Use
    }

    pub fn method(&self) -> Method {
        self.agent.method()
    }

    /// The round whose observations the next [`Task::step`] takes.
    pub fn round(&self) -> u32 {
        self.round
    }

    pub fn robots(&self) -> usize {
        self.active.len()
    }

    pub fn is_active(&self, robot: usize) -> bool {
        self.active.get(robot).copied().unwrap_or(false)
    }

    /// The active robots, in task order.
    pub fn active_robots(&self) -> Vec<usize> {
        (0..self.active.len()).filter(|&r| self.active[r]).collect()
    }

    /// Takes a robot out of the task (its liveliness went, or it stayed silent).
    pub fn lose(&mut self, robot: usize) {
        if let Some(a) = self.active.get_mut(robot) {
            *a = false;
        }
    }

    /// Where each robot was last seen.
    pub fn positions(&self) -> &[usize] {
        &self.at
    }

    /// The shared belief.
    pub fn belief(&self) -> &Belief {
        self.agent.belief()
    }

    /// What the task plans with.
    pub fn plan(&self) -> &Arc<dyn Plan> {
        &self.plan
    }

    /// Total cost so far.
    pub fn cost(&self) -> f64 {
        self.cost
    }

    pub fn is_over(&self) -> bool {
        self.ended
    }

    /// Whether the agent uses context at all (the caller need not fuse images otherwise).
    pub fn uses_context(&self) -> bool {
        self.agent.wants_context()
    }

    /// Whether this round's observations call for the context likelihood `lambda` (a robot
    /// detected the target and the agent uses context). The caller then computes `lambda` on
    /// the global graph with this round's images fused, and passes it to [`Task::step`].
    pub fn needs_lambda(&self, observations: &[RobotObservation]) -> bool {
        self.observes()
            && self.agent.wants_context()
            && observations
                .iter()
                .any(|o| o.detected && self.is_active(o.robot))
    }

    /// Applies a round's observations (one per active robot; others are ignored) and decides.
    pub fn step(
        &mut self,
        observations: &[RobotObservation],
        lambda: Option<&[f64]>,
    ) -> Result<StepOutcome, AgentError> {
        let robots = self.active.len();
        if let Some(o) = observations.iter().find(|o| o.robot >= robots) {
            return Err(AgentError::Robot {
                robot: o.robot,
                robots,
            });
        }
        if self.ended {
            return Ok(StepOutcome {
                commands: Vec::new(),
                end: Some(self.end(None, None, EndReason::NoRobotsLeft)),
                biased: false,
            });
        }
        if !self.active.iter().any(|&a| a) {
            return Ok(self.finish(None, None, EndReason::NoRobotsLeft, Vec::new(), false));
        }
        let mut order: Vec<&RobotObservation> = observations
            .iter()
            .filter(|o| self.active[o.robot])
            .collect();
        order.sort_by_key(|o| o.robot);
        order.dedup_by_key(|o| o.robot);
        order.sort_by_key(|o| o.detected);
        let mut biased = false;
        if self.observes() {
            let context = self.agent.wants_context();
            for o in &order {
                self.cost += o.cost;
                // Round 0's image is a look at the start (see the module doc).
                let Some(j) = o.action.or((self.round == 0).then_some(o.waypoint)) else {
                    continue;
                };
                let l = if o.detected { lambda } else { None };
                biased |= o.detected && context && l.is_some();
                self.agent
                    .observe(&*self.plan, o.robot, j, o.waypoint, o.detected, l)?;
            }
        }
        for o in &order {
            self.at[o.robot] = o.waypoint;
        }
        if self.round >= self.max_rounds {
            return Ok(self.finish(None, None, EndReason::StepLimit, Vec::new(), biased));
        }
        self.round += 1;
        let mut commands = Vec::new();
        let tpr = self.plan.params().tpr;
        let mut planned: Option<Vec<f64>> = None;
        let mut claimed: Vec<usize> = Vec::new();
        // Sequential coordination lets the most promising robot choose first (module doc).
        let by_mass = self.coordination == Coordination::Sequential
            && self.turn_order == TurnOrder::Mass
            && self.agent.coordinates();
        let mut remaining: Vec<usize> = (0..robots).filter(|&r| self.active[r]).collect();
        while !remaining.is_empty() {
            let acting = planned
                .clone()
                .unwrap_or_else(|| self.agent.belief().acting().to_vec());
            let (r, mut action) = if by_mass && remaining.len() > 1 {
                let mut best: Option<(f64, f64, usize, SearchAction)> = None;
                for &r in &remaining {
                    let a = self.agent.decide(&*self.plan, r, self.at[r], &acting)?;
                    let worth = turn_worth(a, &acting, &claimed);
                    let to = match a {
                        SearchAction::Go(j) | SearchAction::Report(j) => j,
                    };
                    let metres = self.plan.distance_m(self.at[r], to);
                    if best
                        .as_ref()
                        .is_none_or(|(w, m, _, _)| worth > *w || (worth == *w && metres < *m))
                    {
                        best = Some((worth, metres, r, a));
                    }
                }
                let Some((_, _, r, a)) = best else { break };
                (r, a)
            } else {
                let r = remaining[0];
                (r, self.agent.decide(&*self.plan, r, self.at[r], &acting)?)
            };
            remaining.retain(|&x| x != r);
            if let (Coordination::Sequential, SearchAction::Go(j)) = (self.coordination, action) {
                if claimed.contains(&j) && self.agent.coordinates() {
                    if let Some(k) = spread(&*self.plan, &acting, self.at[r], &claimed) {
                        action = SearchAction::Go(k);
                    }
                }
                if let SearchAction::Go(j) = action {
                    claimed.push(j);
                    planned = Some(after_a_miss(&acting, j, tpr));
                }
            }
            if let SearchAction::Report(j) = action {
                return Ok(self.finish(
                    Some(j),
                    Some(r),
                    EndReason::Reported,
                    vec![(r, action)],
                    biased,
                ));
            }
            commands.push((r, action));
        }
        commands.sort_by_key(|(r, _)| *r);
        Ok(StepOutcome {
            commands,
            end: None,
            biased,
        })
    }

    fn end(&self, reported: Option<usize>, reporter: Option<usize>, reason: EndReason) -> TaskEnd {
        TaskEnd {
            reported,
            reporter,
            reason,
            rounds: self.round,
            cost: self.cost,
        }
    }

    fn finish(
        &mut self,
        reported: Option<usize>,
        reporter: Option<usize>,
        reason: EndReason,
        commands: Vec<(usize, SearchAction)>,
        biased: bool,
    ) -> StepOutcome {
        self.ended = true;
        StepOutcome {
            commands,
            end: Some(self.end(reported, reporter, reason)),
            biased,
        }
    }
}
