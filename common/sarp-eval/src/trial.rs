//! One trial: the simulated world (`sarp_sim`) and in-process perception (fusion, context)
//! driving the same agent ([`sarp_agent::Task`]) that the policy service drives over the bus.
//!
//! # What a trial is
//!
//! A held-out floor plan, one ALFRED trial placement of it, a target object and a start
//! waypoint, all drawn from the trial's seed ([`sarp_sim::sample_trial`]). Success means the
//! reported waypoint holds an object of the target type.
//!
//! # Identical trials across methods
//!
//! All randomness comes from the trial seed, keyed by *what* is random ([`sarp_sim::seed`]):
//! two methods that stand at the same waypoint for the same time see the same image.
//!
//! # The loop (Algorithm 1, the world's side)
//!
//! Every robot takes an image where it starts; then, round by round until the task ends: each
//! image is fused into the global scene graph; when the round's observations call for it (a
//! detection, an agent that uses context), `lambda` is computed on the graph with the round's
//! images fused ([`sarp_context::context_lambda`], the function the inference service calls);
//! the task's step applies the observations and decides every robot's action; each `go` is
//! executed (it arrives with probability `p_move`) and the image taken on arrival gives the
//! next observation. A task that reaches the step limit without a report fails, with the cost
//! spent so far.

use crate::error::EvalError;
use crate::map::SearchMap;
use crate::oracle::{spl, Oracle};
use crate::setup::{Setup, Solved};
use sarp_agent::{
    build_agent, context_prior_belief, predefined_route, AgentInputs, AgentSpec, Plan,
    RobotObservation, Task,
};
use sarp_context::{graph_lambda, graph_prior, GraphQuery};
use sarp_fusion::{FusionConfig, GlobalGraph};
use sarp_pomdp::target_search::SearchAction;
use sarp_sim::{robot_seed, trial_world, Motion, SimRobot};
use sarp_world::{Scene, VISIBILITY_M};
use serde::Serialize;
use std::sync::Arc;

pub use sarp_agent::{step_limit, Method};
pub use sarp_sim::{mix_seed, TrialSpec};

/// One action taken.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Step {
    /// The robot's index in the task (omitted for the first robot, so one-robot trials read as
    /// they always did).
    #[serde(skip_serializing_if = "is_zero")]
    pub robot: usize,
    /// `go_j` (false) or `report_j` (true).
    pub report: bool,
    /// The action's waypoint `j`.
    pub waypoint: usize,
    pub from: usize,
    /// Where the robot is after the action.
    pub to: usize,
    /// The action's cost (minus its reward for `go`, 0 for `report`).
    pub cost: f64,
    /// Metres travelled.
    pub distance_m: f64,
    /// The observation after a `go`.
    pub detected: Option<bool>,
}

fn is_zero(x: &usize) -> bool {
    *x == 0
}

/// What a method did in a trial.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrialOutcome {
    pub method: Method,
    pub steps: Vec<Step>,
    /// Sum of the `go` actions' costs.
    pub cost: f64,
    pub distance_m: f64,
    pub reported: Option<usize>,
    pub success: bool,
    pub hit_step_limit: bool,
    /// Every context bias applied (SARP's methods only): how strongly `lambda` favoured the
    /// detection site, and whether the detection there was a true one.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub biases: Vec<BiasRecord>,
    /// When the robots first had the target in view: where a team's time to find goes.
    pub first_sight: FirstSight,
    /// The best possible search of the same trial ([`crate::oracle`]); `None` when no robot
    /// can reach the target.
    pub oracle: Option<Oracle>,
}

/// The rounds in which a robot first stood where the target is, and in which one first
/// detected it there: 0 for the robots' first images where they start (recorded even when the
/// task skips the first look), k for what a robot saw after its k-th action (as
/// [`TrialOutcome::rounds`] counts actions). A task's rounds split roughly into reaching the
/// target (`visit`), the detector's misses there (`detection - visit`) and confirming and
/// reporting (`rounds - detection`): more robots shorten the first, not the other two.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct FirstSight {
    pub visit: Option<u32>,
    pub detection: Option<u32>,
}

impl FirstSight {
    /// Records that in `round` a robot stood at `at` and did (or did not) detect the target.
    pub fn see(&mut self, round: u32, at: usize, detected: bool, truth: &[usize]) {
        if truth.contains(&at) {
            self.visit.get_or_insert(round);
            if detected {
                self.detection.get_or_insert(round);
            }
        }
    }
}

impl TrialOutcome {
    /// Rounds of decisions until the task ended (time to find, for a team): the most actions
    /// any one robot took.
    pub fn rounds(&self) -> usize {
        let mut per_robot = std::collections::BTreeMap::new();
        for s in &self.steps {
            *per_robot.entry(s.robot).or_insert(0usize) += 1;
        }
        per_robot.values().copied().max().unwrap_or(0)
    }

    /// SPL of the trial ([`crate::oracle::spl`]), when it has an oracle.
    pub fn spl(&self) -> Option<f64> {
        let o = self.oracle?;
        Some(spl(self.success, o.distance_m, self.distance_m))
    }
}

/// One context bias: `lambda` at the waypoint where a robot detected the target, over the mean
/// of `lambda` at the other waypoints. The paper's Table II shows 1.4-1.8x at the detection
/// site; the detector's own evidence is its TPR / FPR.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BiasRecord {
    pub site: usize,
    pub ratio: f64,
    /// The target is at the detection site (a true positive).
    pub true_detection: bool,
}

/// The agent of `method` for a trial on `map` with robots starting at `starts`: CORPP's prior
/// from its rules, the predefined tour from each start.
pub fn agent_spec<M: SearchMap>(
    setup: &Setup,
    method: Method,
    floor_plan: &str,
    target: &str,
    map: &M,
    waypoints: Option<&sarp_world::WaypointMap>,
    starts: &[usize],
) -> Result<AgentSpec, EvalError> {
    let inputs = match method {
        // SARP's context prior needs the warm graph: `run_team_trial` builds it.
        Method::Sarp | Method::SarpCarryBias | Method::SarpPrior | Method::Uniform => {
            AgentInputs::default()
        }
        Method::Corpp => {
            let plan = setup.world.floor_plan(floor_plan)?;
            let waypoints = waypoints.ok_or(EvalError::CorppNeedsFloorPlan)?;
            AgentInputs::with_prior(setup.rules.prior(target, plan, waypoints))
        }
        Method::Predefined => {
            AgentInputs::with_routes(starts.iter().map(|&s| predefined_route(map, s)).collect())
        }
        // One room: the room type's frequency spread over its waypoints is uniform.
        Method::RoomType => AgentInputs::with_prior(vec![1.0 / map.len().max(1) as f64; map.len()]),
    };
    Ok(AgentSpec::of(method, inputs)?)
}

/// Runs one method on one trial of Table I (one robot), by the paper's loop: unless the
/// set-up says otherwise, the first image does not update the belief ([`FirstLook::Skip`]).
///
/// [`FirstLook::Skip`]: sarp_agent::FirstLook::Skip
pub fn run_trial(
    setup: &Setup,
    spec: &TrialSpec,
    method: Method,
) -> Result<TrialOutcome, EvalError> {
    let first_look = setup
        .config
        .first_look
        .unwrap_or(sarp_agent::FirstLook::Skip);
    run_trial_with(
        setup,
        spec,
        method,
        &[spec.start],
        setup.config.coordination,
        first_look,
    )
}

/// Runs one method on a trial with one robot per start (the first robot's seed is the
/// trial's, the others' derived from it, as `sim-robot` does), as `sarp search` runs it:
/// unless the set-up says otherwise, every image counts, the first one too. The policy is
/// solved for the first start.
pub fn run_team_trial(
    setup: &Setup,
    spec: &TrialSpec,
    method: Method,
    starts: &[usize],
) -> Result<TrialOutcome, EvalError> {
    run_team_trial_with(setup, spec, method, starts, setup.config.coordination)
}

/// [`run_team_trial`] with the team's coordination given (the team experiment compares both
/// on the same trials).
pub fn run_team_trial_with(
    setup: &Setup,
    spec: &TrialSpec,
    method: Method,
    starts: &[usize],
    coordination: sarp_agent::Coordination,
) -> Result<TrialOutcome, EvalError> {
    let first_look = setup.config.first_look.unwrap_or_default();
    run_trial_with(setup, spec, method, starts, coordination, first_look)
}

fn run_trial_with(
    setup: &Setup,
    spec: &TrialSpec,
    method: Method,
    starts: &[usize],
    coordination: sarp_agent::Coordination,
    first_look: sarp_agent::FirstLook,
) -> Result<TrialOutcome, EvalError> {
    let tw = trial_world(&setup.world, spec)?;
    let n = tw.waypoints.len();
    if let Some(&s) = starts.iter().find(|&&s| s >= n) {
        return Err(EvalError::Start {
            floor_plan: spec.floor_plan.clone(),
            start: s,
            waypoints: n,
        });
    }
    let first = *starts.first().ok_or(EvalError::NoRobots)?;
    let q = setup.quantised_rates(&spec.target);
    let solved = setup.policy(&spec.floor_plan, q, first)?;
    let mut agent = agent_spec(
        setup,
        method,
        &spec.floor_plan,
        &spec.target,
        tw.waypoints,
        Some(tw.waypoints),
        starts,
    )?;
    let mut warm = None;
    if method == Method::SarpPrior {
        let graph = survey(setup, spec, &solved)?;
        let query = GraphQuery {
            target: &spec.target,
            positions: &tw.waypoints.positions,
            radius_m: VISIBILITY_M,
        };
        let lambda0 = graph_prior(&*setup.prior_data, &graph, &query);
        let prior = context_prior_belief(&lambda0, setup.config.prior_mix);
        agent = AgentSpec::of(method, AgentInputs::with_prior(prior))?;
        warm = Some(graph);
    }
    let episode = Episode {
        setup,
        scenes: vec![&tw.scene],
        truth: &tw.truth,
        target: &spec.target,
        starts: starts.to_vec(),
        seed: spec.seed,
        plan: solved,
        graph: warm,
        coordination,
        first_look,
        turn_order: setup.config.turn_order,
    };
    run_episode(&episode, tw.waypoints, agent, None)
}

/// One search episode on any map (Table I trials, team trials, H-2's sub-map, buildings).
pub struct Episode<'a> {
    pub setup: &'a Setup,
    /// The scene of each room of the map (one for a floor plan; see `SearchMap::frame`).
    pub scenes: Vec<&'a Scene>,
    /// Locations holding an object of the target type.
    pub truth: &'a [usize],
    pub target: &'a str,
    /// One start per robot, in task order.
    pub starts: Vec<usize>,
    pub seed: u64,
    /// What the task plans with: the k = 0 model and policy of this map, target class and
    /// first start, or a building's hierarchical plan.
    pub plan: Arc<dyn Plan>,
    /// The global graph the fleet holds when the task starts (`None`: an empty one).
    pub graph: Option<GlobalGraph>,
    /// How the robots share the decision.
    pub coordination: sarp_agent::Coordination,
    /// Whether the robots' first images update the belief.
    pub first_look: sarp_agent::FirstLook,
    /// The order of the robots' turns under sequential coordination.
    pub turn_order: sarp_agent::TurnOrder,
}

/// Seed stream of the survey behind the context prior (a room's or a house's).
pub(crate) const STREAM_SURVEY: u64 = 0x5355_5256;

/// The graph an earlier visit left: one robot (its own seed) looks once at every waypoint of
/// the floor plan along the predefined tour, in another placement of the same floor plan when
/// it has one (objects move between tasks; furniture stays), so the prior knows the room but
/// not where this trial put the target. Its cost is not charged to the task.
pub fn survey(setup: &Setup, spec: &TrialSpec, solved: &Solved) -> Result<GlobalGraph, EvalError> {
    let world = &setup.world;
    let placements = world.trials(&spec.floor_plan).count();
    let other = if placements > 1 {
        (spec.placement + 1) % placements
    } else {
        spec.placement
    };
    let trial = world
        .trials(&spec.floor_plan)
        .nth(other)
        .ok_or_else(|| EvalError::NoTrials(spec.floor_plan.clone()))?;
    let scene = world.scene_of(trial)?;
    let waypoints = world.waypoints(&spec.floor_plan)?;
    let mut motion = Motion::of(&solved.params);
    motion.p_move = 1.0;
    let mut robot = SimRobot::new(
        &setup.detector,
        &scene,
        waypoints,
        "survey",
        &spec.target,
        0,
        mix_seed(spec.seed, &[STREAM_SURVEY]),
        motion,
    )?;
    survey_tour(&mut robot, waypoints)
}

/// The graph of one survey robot's looks: where it stands, then at every stop of the
/// predefined tour from location 0 (a survey robot always moves: `p_move` 1).
pub(crate) fn survey_tour<M: SearchMap>(
    robot: &mut SimRobot<'_, M>,
    map: &M,
) -> Result<GlobalGraph, EvalError> {
    let mut graph = GlobalGraph::new(FusionConfig::default())?;
    graph.fuse(&robot.look())?;
    for j in predefined_route(map, 0) {
        robot.go(j);
        graph.fuse(&robot.look())?;
    }
    Ok(graph)
}

/// The global scene graph of an episode, fused in-process as graph fusion does on the bus.
struct Perception {
    graph: GlobalGraph,
}

impl Perception {
    fn lambda<M: SearchMap>(
        &self,
        setup: &Setup,
        target: &str,
        map: &M,
    ) -> Result<Vec<f64>, EvalError> {
        let positions = map.positions();
        let query = GraphQuery {
            target,
            positions: &positions,
            radius_m: VISIBILITY_M,
        };
        Ok(graph_lambda(
            &*setup.context_data,
            &self.graph,
            &query,
            &setup.config.context,
        )?
        .values)
    }
}

/// Runs an episode: the simulated robots and in-process perception feed the agent's task
/// round by round (see the module doc).
pub fn run_episode<M: SearchMap>(
    ep: &Episode,
    map: &M,
    agent: AgentSpec,
    max_rounds: Option<u32>,
) -> Result<TrialOutcome, EvalError> {
    let n = map.len();
    let method = agent.method();
    let motion = Motion::of(ep.plan.params());
    let mut robots = ep
        .starts
        .iter()
        .enumerate()
        .map(|(i, &s)| {
            SimRobot::in_rooms(
                &ep.setup.detector,
                ep.scenes.clone(),
                map,
                &format!("r{}", i + 1),
                ep.target,
                s,
                robot_seed(ep.seed, i),
                motion,
            )
        })
        .collect::<Result<Vec<_>, _>>()?;
    let mut task = Task::new(
        build_agent(agent, n)?,
        ep.plan.clone(),
        &ep.starts,
        max_rounds,
    )?
    .with_coordination(ep.coordination)
    .with_first_look(ep.first_look)
    .with_turn_order(ep.turn_order);
    let context = task.uses_context();
    let mut perception = Perception {
        graph: match &ep.graph {
            Some(g) => g.clone(),
            None => GlobalGraph::new(FusionConfig::default())?,
        },
    };
    let mut observations = Vec::with_capacity(robots.len());
    let mut sight = FirstSight::default();
    for (i, r) in robots.iter_mut().enumerate() {
        let g = r.look();
        if context {
            perception.graph.fuse(&g)?;
        }
        let detected = r.detected(&g);
        sight.see(0, r.at(), detected, ep.truth);
        observations.push(RobotObservation {
            robot: i,
            action: None,
            waypoint: r.at(),
            detected,
            cost: 0.0,
        });
    }
    let mut steps = Vec::new();
    let mut biases = Vec::new();
    let reported = loop {
        let lambda = if task.needs_lambda(&observations) {
            let l = perception.lambda(ep.setup, ep.target, map)?;
            for o in observations.iter().filter(|o| o.detected) {
                let others: Vec<f64> = (0..n).filter(|&i| i != o.waypoint).map(|i| l[i]).collect();
                let mean = others.iter().sum::<f64>() / others.len().max(1) as f64;
                biases.push(BiasRecord {
                    site: o.waypoint,
                    ratio: if mean > 0.0 {
                        l[o.waypoint] / mean
                    } else {
                        f64::INFINITY
                    },
                    true_detection: ep.truth.contains(&o.waypoint),
                });
            }
            Some(l)
        } else {
            None
        };
        let out = task.step(&observations, lambda.as_deref())?;
        if let Some(end) = out.end {
            if let (Some(j), Some(r)) = (end.reported, end.reporter) {
                let at = robots[r].at();
                steps.push(Step {
                    robot: r,
                    report: true,
                    waypoint: j,
                    from: at,
                    to: at,
                    cost: 0.0,
                    distance_m: 0.0,
                    detected: None,
                });
            }
            break end.reported;
        }
        observations.clear();
        for (r, action) in out.commands {
            let SearchAction::Go(j) = action else {
                continue;
            };
            let robot = &mut robots[r];
            let from = robot.at();
            let m = robot.go(j);
            let g = robot.look();
            if context {
                perception.graph.fuse(&g)?;
            }
            let detected = robot.detected(&g);
            sight.see(task.round(), robot.at(), detected, ep.truth);
            steps.push(Step {
                robot: r,
                report: false,
                waypoint: j,
                from,
                to: robot.at(),
                cost: m.cost,
                distance_m: m.distance_m,
                detected: Some(detected),
            });
            observations.push(RobotObservation {
                robot: r,
                action: Some(j),
                waypoint: robot.at(),
                detected,
                cost: m.cost,
            });
        }
    };
    let mut outcome = finish(method, steps, reported, ep.truth);
    outcome.biases = biases;
    outcome.first_sight = sight;
    outcome.oracle = Oracle::of(map, &ep.starts, ep.truth, &motion);
    Ok(outcome)
}

pub(crate) fn finish(
    method: Method,
    steps: Vec<Step>,
    reported: Option<usize>,
    truth: &[usize],
) -> TrialOutcome {
    TrialOutcome {
        method,
        cost: steps.iter().map(|s| s.cost).sum(),
        distance_m: steps.iter().map(|s| s.distance_m).sum(),
        success: reported.is_some_and(|j| truth.contains(&j)),
        hit_step_limit: reported.is_none(),
        steps,
        reported,
        biases: Vec::new(),
        first_sight: FirstSight::default(),
        oracle: None,
    }
}
