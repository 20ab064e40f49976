//! One trial and the agents that run it: the loop of the paper's Algorithm 1 for SARP, and the
//! baselines on the same world and the same simulated perception.
//!
//! # What a trial is
//!
//! A held-out floor plan, one ALFRED trial placement of it, a target object (one placed object
//! that a waypoint sees; the robot searches for its *type*) and a start waypoint, all drawn from
//! the trial's seed ([`sample_trial`]). Success means the reported waypoint holds an object of
//! the target type (detections, the POMDP's observations and the report are about the type).
//!
//! # Identical trials across methods
//!
//! All randomness of a run comes from the trial seed, keyed by *what* is random, never by the
//! order of draws: the `k`-th image taken at waypoint `w` uses the seed `(trial, w, k)` and the
//! outcome of the `i`-th `go` action the seed `(trial, i)`. Two methods that stand at the same
//! waypoint for the same time see the same image.
//!
//! # The loop (Algorithm 1)
//!
//! The robot takes an image where it starts; then, until it reports or the step limit: the
//! image is fused into the global scene graph, the Markov network grows by the image's labels
//! and relations (CALC phi potentials from `D`); the action is `pi(b')`; a `go` is executed
//! (it arrives with probability `p_move`, else the robot stays) and costs the model's reward;
//! the image taken on arrival gives the observation `z` (`target_detected_at`); `b` is
//! Bayes-updated and, on Detected, `b' = eta * lambda .* b` with `lambda(l)` from belief
//! propagation with the labels of the global graph's instances within the visibility radius of
//! each waypoint `l` as evidence. A trial that reaches the step limit without a report fails,
//! with the cost spent so far.

use crate::error::EvalError;
use crate::map::SearchMap;
use crate::setup::{Setup, Solved};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sarp_context::{likelihoods_with, BpOptions, CalcPhi, MarkovNetwork};
use sarp_fusion::{FusionConfig, GlobalGraph};
use sarp_pomdp::belief::{Evidence, SarpBelief};
use sarp_pomdp::target_search::SearchAction;
use sarp_world::{camera_pose, Image, Scene, WaypointMap, VISIBILITY_M};
use serde::Serialize;

/// The agents compared in Table I.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub enum Method {
    /// Algorithm 1 as written: context bias on Detected, `b` stays Bayes-only.
    Sarp,
    /// SARP with the bias carried into later Bayes updates (algorithm.md Section 3).
    SarpCarryBias,
    /// CORPP: rule-based initial belief, then the uniform POMDP's behaviour.
    Corpp,
    /// The same POMDP and policy, uniform prior, no bias.
    Uniform,
    /// A fixed shortest tour over all waypoints, Bayes updates, report the argmax.
    Predefined,
}

impl Method {
    pub const ALL: [Method; 5] = [
        Method::Sarp,
        Method::SarpCarryBias,
        Method::Corpp,
        Method::Uniform,
        Method::Predefined,
    ];

    /// Stable name used in CSV and JSON.
    pub fn as_str(self) -> &'static str {
        match self {
            Method::Sarp => "sarp",
            Method::SarpCarryBias => "sarp_carry_bias",
            Method::Corpp => "corpp",
            Method::Uniform => "uniform",
            Method::Predefined => "predefined",
        }
    }

    /// Column title of the printed table.
    pub fn title(self) -> &'static str {
        match self {
            Method::Sarp => "SARP",
            Method::SarpCarryBias => "SARP+carry",
            Method::Corpp => "CORPP",
            Method::Uniform => "Uniform",
            Method::Predefined => "Predefined",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.as_str() == s)
    }
}

/// Everything that defines a trial; identical for every method.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrialSpec {
    pub floor_plan: String,
    pub trial_id: String,
    /// Index of the placement among the floor plan's trials in the placements file.
    pub placement: usize,
    pub target: String,
    pub start: usize,
    pub seed: u64,
}

/// One action taken.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Step {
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
}

/// The step limit of a floor plan with `n` waypoints: `4 n + 10` actions.
pub fn step_limit(n: usize) -> usize {
    4 * n + 10
}

/// splitmix64-style mixing of a seed with parts, so every random thing has its own stream.
pub fn mix_seed(base: u64, parts: &[u64]) -> u64 {
    let mut s = base ^ 0x5A52_5045_5641_4C00;
    for &p in parts {
        s ^= p;
        s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = s;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        s = z ^ (z >> 31);
    }
    s
}

const STREAM_SAMPLE: u64 = 1;
const STREAM_TRIAL: u64 = 2;
const STREAM_IMAGE: u64 = 3;
const STREAM_MOVE: u64 = 4;

fn plan_number(name: &str) -> u64 {
    name.strip_prefix("FloorPlan")
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| {
            name.bytes()
                .fold(0u64, |h, b| h.wrapping_mul(131) ^ u64::from(b))
        })
}

/// Draws trial `index` of a floor plan from `seed`: a placement with at least one valid target,
/// a target object, a start waypoint. Depends only on (seed, floor plan, index).
pub fn sample_trial(
    setup: &Setup,
    floor_plan: &str,
    seed: u64,
    index: u64,
) -> Result<TrialSpec, EvalError> {
    sample(setup, floor_plan, None, seed, index)
}

/// Like [`sample_trial`] with a fixed target type, drawn among the placements that have one.
pub fn sample_trial_for_target(
    setup: &Setup,
    floor_plan: &str,
    target: &str,
    seed: u64,
    index: u64,
) -> Result<TrialSpec, EvalError> {
    sample(setup, floor_plan, Some(target), seed, index)
}

/// [`sample_trial`], or [`sample_trial_for_target`] when a target is given: the one draw behind
/// every `--seed S [--target T]` command line, so that `sarp search`, `sarp task` and
/// `sim-robot` agree on the placement, target and start.
pub fn sample_trial_with(
    setup: &Setup,
    floor_plan: &str,
    target: Option<&str>,
    seed: u64,
    index: u64,
) -> Result<TrialSpec, EvalError> {
    sample(setup, floor_plan, target, seed, index)
}

fn sample(
    setup: &Setup,
    floor_plan: &str,
    target: Option<&str>,
    seed: u64,
    index: u64,
) -> Result<TrialSpec, EvalError> {
    let world = &setup.world;
    world.floor_plan(floor_plan)?;
    let wps = world.waypoints(floor_plan)?;
    let mut rng = ChaCha8Rng::seed_from_u64(mix_seed(
        seed,
        &[STREAM_SAMPLE, plan_number(floor_plan), index],
    ));
    // Valid (placement, object label) pairs.
    let mut candidates: Vec<(usize, String, String)> = Vec::new();
    let mut all_labels = std::collections::BTreeSet::new();
    for (p, trial) in world.trials(floor_plan).enumerate() {
        let scene = world.scene_of(trial)?;
        for e in scene.targets() {
            let label = &scene.entities[e].label;
            all_labels.insert(label.clone());
            if target.is_none_or(|t| t == label) {
                candidates.push((p, trial.trial_id.clone(), label.clone()));
            }
        }
    }
    if candidates.is_empty() {
        return Err(match target {
            None => EvalError::NoTrials(floor_plan.to_string()),
            Some(t) => EvalError::UnknownTarget {
                floor_plan: floor_plan.to_string(),
                target: t.to_string(),
                examples: all_labels.into_iter().take(8).collect(),
            },
        });
    }
    // A placement first (uniformly among those with a target), then an object of it.
    let mut placements: Vec<usize> = candidates.iter().map(|c| c.0).collect();
    placements.dedup();
    let p = *placements
        .choose(&mut rng)
        .ok_or_else(|| EvalError::NoTrials(floor_plan.to_string()))?;
    let objects: Vec<&(usize, String, String)> = candidates.iter().filter(|c| c.0 == p).collect();
    let (placement, trial_id, label) = objects[rng.gen_range(0..objects.len())].clone();
    let start = rng.gen_range(0..wps.len());
    Ok(TrialSpec {
        floor_plan: floor_plan.to_string(),
        trial_id,
        placement,
        target: label,
        start,
        seed: mix_seed(seed, &[STREAM_TRIAL, plan_number(floor_plan), index]),
    })
}

/// The trial's world as the simulator sees it.
pub(crate) struct TrialWorld<'a> {
    pub scene: Scene,
    pub waypoints: &'a WaypointMap,
    /// Waypoints holding an object of the target type.
    pub truth: Vec<usize>,
}

pub(crate) fn trial_world<'a>(
    setup: &'a Setup,
    spec: &TrialSpec,
) -> Result<TrialWorld<'a>, EvalError> {
    let world = &setup.world;
    let trial = world
        .trials(&spec.floor_plan)
        .nth(spec.placement)
        .ok_or_else(|| EvalError::NoTrials(spec.floor_plan.clone()))?;
    let scene = world.scene_of(trial)?;
    let waypoints = world.waypoints(&spec.floor_plan)?;
    let truth = scene.waypoints_of(&spec.target);
    if truth.is_empty() {
        return Err(EvalError::UnknownTarget {
            floor_plan: spec.floor_plan.clone(),
            target: spec.target.clone(),
            examples: scene
                .targets()
                .map(|e| scene.entities[e].label.clone())
                .take(8)
                .collect(),
        });
    }
    Ok(TrialWorld {
        scene,
        waypoints,
        truth,
    })
}

/// The simulated robot: its position, its camera and its wheels, seeded per trial.
pub(crate) struct Robot<'a> {
    pub at: usize,
    visits: Vec<u64>,
    moves: u64,
    seed: u64,
    setup: &'a Setup,
}

impl<'a> Robot<'a> {
    pub fn new(setup: &'a Setup, n: usize, start: usize, seed: u64) -> Self {
        Self {
            at: start,
            visits: vec![0; n],
            moves: 0,
            seed,
            setup,
        }
    }

    /// An image at the current location (the `k`-th there).
    pub fn look<M: SearchMap>(&mut self, scene: &Scene, map: &M) -> sarp_wire::LocalSceneGraph {
        let w = self.at;
        let k = self.visits[w];
        self.visits[w] += 1;
        let mut rng = ChaCha8Rng::seed_from_u64(mix_seed(self.seed, &[STREAM_IMAGE, w as u64, k]));
        self.setup.detector.observe(
            scene,
            &camera_pose(&map.position(w), 0.0),
            "sim",
            self.moves,
            &mut rng,
        )
    }

    /// Executes `go_j`; returns whether the robot moved.
    pub fn go<M: SearchMap>(&mut self, j: usize, map: &M, p_move: f64) -> bool {
        let mut rng = ChaCha8Rng::seed_from_u64(mix_seed(self.seed, &[STREAM_MOVE, self.moves]));
        self.moves += 1;
        let u: f64 = rng.gen();
        if j != self.at && map.is_adjacent(self.at, j) && u < p_move {
            self.at = j;
            true
        } else {
            false
        }
    }
}

/// The cost of `go_j` from `r` under the model (`go_r` = look again) and the metres it would
/// travel.
pub(crate) fn go_cost<M: SearchMap>(
    params: &sarp_pomdp::target_search::TargetSearchParams,
    map: &M,
    r: usize,
    j: usize,
) -> (f64, f64) {
    if r == j {
        (params.stay_cost, 0.0)
    } else {
        let d = map.distance_m(r, j);
        (
            params.move_cost * d / params.unit_distance,
            if map.is_adjacent(r, j) { d } else { 0.0 },
        )
    }
}

/// A Bayes-only belief over the target's location with any prior (CORPP, predefined). Same
/// update as the POMDP crate's `SarpBelief` (the model's observation table at the robot's
/// known position), which cannot start from a non-uniform belief.
struct PlainBelief {
    b: Vec<f64>,
}

impl PlainBelief {
    fn update(
        &mut self,
        solved: &Solved,
        action: usize,
        robot: usize,
        detected: bool,
        fp: &str,
    ) -> Result<(), EvalError> {
        let model = &solved.model;
        let z = model.observation(&[detected], robot).ok_or_else(|| {
            EvalError::Config(format!("robot location {robot} outside the model"))
        })?;
        let om = model.pomdp().observation(action);
        let self_len = self.b.len();
        let mut norm = 0.0;
        for (e, v) in self.b.iter_mut().enumerate() {
            let s = model.state_index(e, &[], robot).ok_or_else(|| {
                EvalError::Config(format!(
                    "belief over {} locations, model has {}",
                    self_len,
                    model.num_waypoints()
                ))
            })?;
            *v *= om.get(s, z);
            norm += *v;
        }
        if norm <= 0.0 {
            return Err(EvalError::Belief {
                floor_plan: fp.to_string(),
                source: sarp_pomdp::belief::BeliefError::ZeroBias,
            });
        }
        for v in &mut self.b {
            *v /= norm;
        }
        Ok(())
    }
}

/// The context half of SARP: the global scene graph and the Markov network grown from it.
pub(crate) struct Context<'a> {
    graph: GlobalGraph,
    network: MarkovNetwork,
    setup: &'a Setup,
    scene_name: String,
}

impl<'a> Context<'a> {
    pub fn new(setup: &'a Setup, target: &str, scene_name: &str) -> Result<Self, EvalError> {
        Ok(Self {
            graph: GlobalGraph::new(FusionConfig::default())?,
            network: MarkovNetwork::new(target, &setup.dataset, CalcPhi::default()),
            setup,
            scene_name: scene_name.to_string(),
        })
    }

    /// Algorithm 1 lines 6-10 for one image.
    pub fn add(&mut self, g: &sarp_wire::LocalSceneGraph) -> Result<(), EvalError> {
        self.graph.fuse(g)?;
        let im = Image::from_local(g, &self.scene_name);
        self.network
            .add_local_graph(&im.labels, &im.triplets, &self.setup.dataset);
        Ok(())
    }

    /// `lambda(l)` for every location, scaled so the largest is 1 (only ratios matter after
    /// normalising, and the log form survives underflow in large networks).
    pub fn lambda<M: SearchMap>(&self, map: &M) -> Result<Vec<f64>, EvalError> {
        let locations: Vec<Vec<String>> = (0..map.len())
            .map(|l| self.graph.labels_near(&map.position(l), VISIBILITY_M))
            .collect();
        let rep = likelihoods_with(&self.network, &locations, &BpOptions::default())?;
        let max = rep
            .log_values
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        Ok(rep
            .log_values
            .iter()
            .map(|l| {
                if max.is_finite() {
                    (l - max).exp()
                } else {
                    1.0
                }
            })
            .collect())
    }
}

/// A fixed shortest tour from `start` over every location (exact for up to 13 locations,
/// nearest neighbour beyond), expanded into moves between adjacent locations.
pub fn predefined_route<M: SearchMap>(map: &M, start: usize) -> Vec<usize> {
    let n = map.len();
    let order = if n <= 13 {
        held_karp(map, start)
    } else {
        let mut seen = vec![false; n];
        seen[start] = true;
        let mut order = vec![start];
        let mut at = start;
        for _ in 1..n {
            let next = (0..n)
                .filter(|&j| !seen[j])
                .min_by(|&a, &b| map.distance_m(at, a).total_cmp(&map.distance_m(at, b)));
            let Some(next) = next else { break };
            seen[next] = true;
            order.push(next);
            at = next;
        }
        order
    };
    let mut route = Vec::new();
    for leg in order.windows(2) {
        route.extend(hops(map, leg[0], leg[1]));
    }
    route
}

fn held_karp<M: SearchMap>(map: &M, start: usize) -> Vec<usize> {
    let n = map.len();
    let full = 1usize << n;
    let mut cost = vec![f64::INFINITY; full * n];
    let mut parent = vec![usize::MAX; full * n];
    cost[(1 << start) * n + start] = 0.0;
    for mask in 0..full {
        if mask & (1 << start) == 0 {
            continue;
        }
        for last in 0..n {
            let c = cost[mask * n + last];
            if !c.is_finite() {
                continue;
            }
            for next in 0..n {
                if mask & (1 << next) != 0 {
                    continue;
                }
                let m2 = mask | (1 << next);
                let c2 = c + map.distance_m(last, next);
                if c2 < cost[m2 * n + next] {
                    cost[m2 * n + next] = c2;
                    parent[m2 * n + next] = last;
                }
            }
        }
    }
    let mask = full - 1;
    let mut last = (0..n)
        .min_by(|&a, &b| cost[mask * n + a].total_cmp(&cost[mask * n + b]))
        .unwrap_or(start);
    let mut order = vec![last];
    let mut m = mask;
    while last != start {
        let p = parent[m * n + last];
        if p == usize::MAX {
            break;
        }
        m &= !(1 << last);
        last = p;
        order.push(last);
    }
    order.reverse();
    order
}

/// The locations after `a` on a shortest path of adjacent moves to `b` (Dijkstra).
fn hops<M: SearchMap>(map: &M, a: usize, b: usize) -> Vec<usize> {
    let n = map.len();
    let mut dist = vec![f64::INFINITY; n];
    let mut prev = vec![usize::MAX; n];
    let mut done = vec![false; n];
    dist[a] = 0.0;
    for _ in 0..n {
        let Some(u) = (0..n)
            .filter(|&i| !done[i] && dist[i].is_finite())
            .min_by(|&x, &y| dist[x].total_cmp(&dist[y]))
        else {
            break;
        };
        done[u] = true;
        for v in map.neighbours(u) {
            let d = dist[u] + map.distance_m(u, v);
            if d < dist[v] {
                dist[v] = d;
                prev[v] = u;
            }
        }
    }
    let mut path = Vec::new();
    let mut at = b;
    while at != a {
        if prev[at] == usize::MAX {
            return Vec::new();
        }
        path.push(at);
        at = prev[at];
    }
    path.reverse();
    path
}

pub(crate) fn argmax(b: &[f64]) -> usize {
    let mut best = 0;
    for (i, &v) in b.iter().enumerate() {
        if v > b[best] {
            best = i;
        }
    }
    best
}

/// Runs one method on one trial of Table I.
pub fn run_trial(
    setup: &Setup,
    spec: &TrialSpec,
    method: Method,
) -> Result<TrialOutcome, EvalError> {
    let tw = trial_world(setup, spec)?;
    let n = tw.waypoints.len();
    if spec.start >= n {
        return Err(EvalError::Config(format!(
            "start waypoint {} out of range: {} has {n} waypoints",
            spec.start, spec.floor_plan
        )));
    }
    let q = setup.quantised_rates(&spec.target);
    let solved = setup.policy(&spec.floor_plan, q, spec.start)?;
    let prior = match method {
        Method::Corpp => {
            let plan = setup.world.floor_plan(&spec.floor_plan)?;
            Some(setup.rules.prior(&spec.target, plan, tw.waypoints))
        }
        _ => None,
    };
    let episode = Episode {
        setup,
        scene: &tw.scene,
        truth: &tw.truth,
        target: &spec.target,
        start: spec.start,
        seed: spec.seed,
        solved: &solved,
    };
    run_episode(&episode, tw.waypoints, method, prior)
}

/// One search episode on any map (Table I trials and H-2's sub-map).
pub(crate) struct Episode<'a> {
    pub setup: &'a Setup,
    pub scene: &'a Scene,
    /// Locations holding an object of the target type.
    pub truth: &'a [usize],
    pub target: &'a str,
    pub start: usize,
    pub seed: u64,
    /// The k = 0 model and policy of this map, target class and start.
    pub solved: &'a Solved,
}

/// The loop of Algorithm 1 (SARP, carry-bias) and the baselines' loops.
pub(crate) fn run_episode<M: SearchMap>(
    ep: &Episode,
    map: &M,
    method: Method,
    prior: Option<Vec<f64>>,
) -> Result<TrialOutcome, EvalError> {
    let n = map.len();
    let solved = ep.solved;
    let model = &solved.model;
    let fp = ep.scene.floor_plan.as_str();
    let belief_err = |source| EvalError::Belief {
        floor_plan: fp.to_string(),
        source,
    };
    let mut robot = Robot::new(ep.setup, n, ep.start, ep.seed);
    let mut context = match method {
        Method::Sarp | Method::SarpCarryBias => Some(Context::new(ep.setup, ep.target, fp)?),
        _ => None,
    };
    let mut sarp = match method {
        Method::Sarp | Method::Uniform => {
            Some(SarpBelief::new(model, ep.start, false).map_err(belief_err)?)
        }
        Method::SarpCarryBias => Some(SarpBelief::new(model, ep.start, true).map_err(belief_err)?),
        _ => None,
    };
    let mut plain = PlainBelief {
        b: prior.unwrap_or_else(|| vec![1.0 / n as f64; n]),
    };
    if plain.b.len() != n {
        return Err(EvalError::Config(format!(
            "prior has {} entries for {n} locations",
            plain.b.len()
        )));
    }
    let route = if method == Method::Predefined {
        predefined_route(map, ep.start)
    } else {
        Vec::new()
    };
    let mut route_pos = 0;
    let no_belief = || EvalError::Config("agent has no belief".into());

    let mut image = robot.look(ep.scene, map);
    let mut image_fused = false;
    let mut steps = Vec::new();
    let mut reported = None;
    for _ in 0..step_limit(n) {
        if let Some(c) = context.as_mut() {
            if !image_fused {
                c.add(&image)?;
            }
        }
        let r = robot.at;
        // a = pi(b')
        let action = match method {
            Method::Predefined => {
                while route_pos < route.len() && route[route_pos] == r {
                    route_pos += 1;
                }
                match route.get(route_pos) {
                    Some(&j) => SearchAction::Go(j),
                    None => SearchAction::Report(argmax(&plain.b)),
                }
            }
            Method::Corpp => {
                let full = model
                    .full_belief(&plain.b, r)
                    .map_err(|source| EvalError::Model {
                        floor_plan: fp.to_string(),
                        source,
                    })?;
                decode(model, solved.policy.action(&full)?)?
            }
            _ => {
                let b = sarp.as_ref().ok_or_else(no_belief)?;
                decode(model, b.select_action(&solved.policy)?)?
            }
        };
        let j = match action {
            SearchAction::Report(j) => {
                steps.push(Step {
                    report: true,
                    waypoint: j,
                    from: r,
                    to: r,
                    cost: 0.0,
                    distance_m: 0.0,
                    detected: None,
                });
                reported = Some(j);
                break;
            }
            SearchAction::Go(j) => j,
        };
        let (cost, d) = go_cost(&solved.params, map, r, j);
        let moved = robot.go(j, map, solved.params.p_move);
        image = robot.look(ep.scene, map);
        image_fused = false;
        let at = robot.at;
        let detected = map.detected_at(&image, ep.target, at);
        steps.push(Step {
            report: false,
            waypoint: j,
            from: r,
            to: at,
            cost,
            distance_m: if moved { d } else { 0.0 },
            detected: Some(detected),
        });
        let a = model.go(j);
        match method {
            Method::Sarp | Method::SarpCarryBias => {
                let b = sarp.as_mut().ok_or_else(no_belief)?;
                if detected {
                    // The arrival image joins the graph before belief propagation.
                    let c = context.as_mut().ok_or_else(no_belief)?;
                    c.add(&image)?;
                    image_fused = true;
                    let lambda = c.lambda(map)?;
                    b.update(a, at, Evidence::Detected(&lambda))
                        .map_err(belief_err)?;
                } else {
                    b.update(a, at, Evidence::NotDetected).map_err(belief_err)?;
                }
            }
            Method::Uniform => {
                let b = sarp.as_mut().ok_or_else(no_belief)?;
                let ones = vec![1.0; n];
                let ev = if detected {
                    Evidence::Detected(&ones)
                } else {
                    Evidence::NotDetected
                };
                b.update(a, at, ev).map_err(belief_err)?;
            }
            Method::Corpp | Method::Predefined => {
                plain.update(solved, a, at, detected, fp)?;
            }
        }
    }
    Ok(finish(method, steps, reported, ep.truth))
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
    }
}

pub(crate) fn decode(
    model: &sarp_pomdp::target_search::TargetSearchModel,
    a: usize,
) -> Result<SearchAction, EvalError> {
    model
        .decode_action(a)
        .ok_or_else(|| EvalError::Config(format!("policy chose action {a} outside the model")))
}
