//! H-2, the paper's scalability experiment, on three locations: k = 0, 1, 2, ... non-target
//! objects are added to the uniform POMDP's state (each with its own location, so the state
//! space grows as `N^(k+1) x N`, and observations become joint) and, as context, to SARP's
//! scene graph; cost, success and solve time are compared against k.
//!
//! # Setup (choices where the paper is silent)
//!
//! * Three locations: in the chosen floor plan, the waypoint with the most neighbours and its
//!   two nearest other waypoints ([`SubMap`]). A placement of the floor plan whose objects
//!   in those locations offer `max_extra_objects` labels with a single instance there (the
//!   extra objects: the POMDP models one location per object) and at least one other object
//!   type (the targets).
//! * The extra objects are drawn once from the seed and added in a fixed order, so step k adds
//!   one object to the set of step k - 1. Trial i has the same target and start for every k.
//! * The world of a trial holds only the target's instances and the k extra objects, for both
//!   methods: SARP's global graph (and so its Markov network) grows from exactly those.
//! * Both methods' policies use the same deterministic solver budget, so the growth of the
//!   state space shows up as a poorer policy for the baseline, as in the paper.

use crate::error::EvalError;
use crate::map::{SearchMap, SubMap};
use crate::setup::{solve_model, Setup, Solved};
use crate::stats::{summarise, Summary};
use crate::trial::{
    finish, mix_seed, run_episode, step_limit, Episode, Method, Step, TrialOutcome,
};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use sarp_agent::AgentSpec;
use sarp_pomdp::target_search::{ObjectDetector, SearchAction, WaypointGraph};
use sarp_sim::{Motion, SimRobot};
use sarp_world::{eval_floor_plans, EntityKind, Scene, SceneRelation};
use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// What to run.
#[derive(Debug, Clone, PartialEq)]
pub struct H2Config {
    /// `None`: the first held-out floor plan (kitchens first) that has a suitable placement.
    pub floor_plan: Option<String>,
    pub max_extra_objects: usize,
    /// Trials per k.
    pub trials: usize,
    pub seed: u64,
}

impl Default for H2Config {
    fn default() -> Self {
        Self {
            floor_plan: None,
            max_extra_objects: 3,
            trials: 100,
            seed: 2022,
        }
    }
}

/// The results of one k.
#[derive(Debug, Clone, Serialize)]
pub struct H2Row {
    pub k: usize,
    pub extra_objects: Vec<String>,
    /// States of the baseline's POMDP (`N^(k+1) x N + 1`).
    pub uniform_states: usize,
    pub uniform: Summary,
    pub sarp: Summary,
    /// Mean wall-clock seconds per offline solve (not deterministic: machine load).
    pub uniform_solve_s: f64,
    pub sarp_solve_s: f64,
    pub uniform_solves: usize,
    pub sarp_solves: usize,
}

#[derive(Debug, Clone, Serialize)]
pub struct H2Result {
    pub floor_plan: String,
    pub trial_id: String,
    /// The full map's waypoint indices of the three locations.
    pub locations: Vec<usize>,
    pub extra_objects: Vec<String>,
    pub targets: Vec<String>,
    pub trials: usize,
    pub seed: u64,
    pub rows: Vec<H2Row>,
}

type Key = (usize, u32, u32, usize);

const STREAM_H2_EXTRAS: u64 = 0x4832_0001;
const STREAM_H2_TRIAL: u64 = 0x4832_0002;
const STREAM_H2_SEED: u64 = 0x4832_0003;
type Slot = Arc<Mutex<Option<Arc<Solved>>>>;

struct Cache {
    slots: Mutex<HashMap<Key, Slot>>,
    times: Mutex<BTreeMap<(bool, usize), Vec<f64>>>,
}

impl Cache {
    /// The policy of (k, rates, start); `joint` marks the baseline's k-object model.
    fn get(
        &self,
        key: Key,
        joint: bool,
        solve: impl FnOnce() -> Result<Solved, EvalError>,
    ) -> Result<Arc<Solved>, EvalError> {
        let slot = {
            let mut m = self.slots.lock().unwrap_or_else(|e| e.into_inner());
            m.entry(key).or_default().clone()
        };
        let mut g = slot.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(s) = g.as_ref() {
            return Ok(s.clone());
        }
        let t0 = Instant::now();
        let s = Arc::new(solve()?);
        self.times
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .entry((joint, key.0))
            .or_default()
            .push(t0.elapsed().as_secs_f64());
        *g = Some(s.clone());
        Ok(s)
    }
}

struct Arena {
    floor_plan: String,
    trial_id: String,
    placement: usize,
    members: Vec<usize>,
    extras: Vec<String>,
    targets: Vec<String>,
}

fn choose_members(w: &sarp_world::WaypointMap) -> Option<Vec<usize>> {
    let n = w.len();
    if n < 3 {
        return None;
    }
    let hub = (0..n).max_by(|&a, &b| {
        w.neighbours(a)
            .len()
            .cmp(&w.neighbours(b).len())
            .then(b.cmp(&a))
    })?;
    let mut others: Vec<usize> = (0..n).filter(|&j| j != hub).collect();
    others.sort_by(|&a, &b| {
        w.distance_m(hub, a)
            .total_cmp(&w.distance_m(hub, b))
            .then(a.cmp(&b))
    });
    let mut m = vec![hub, others[0], others[1]];
    m.sort_unstable();
    Some(m)
}

fn find_arena(setup: &Setup, config: &H2Config) -> Result<Arena, EvalError> {
    let plans = match &config.floor_plan {
        Some(p) => vec![p.clone()],
        None => eval_floor_plans(),
    };
    for plan in &plans {
        setup.world.floor_plan(plan)?;
        let wps = setup.world.waypoints(plan)?;
        let Some(members) = choose_members(wps) else {
            continue;
        };
        for (p, trial) in setup.world.trials(plan).enumerate() {
            let scene = setup.world.scene_of(trial)?;
            let inside: Vec<&sarp_world::Entity> = scene
                .entities
                .iter()
                .filter(|e| e.waypoint.is_some_and(|w| members.contains(&w)))
                .collect();
            let mut count: BTreeMap<&str, usize> = BTreeMap::new();
            for e in &inside {
                *count.entry(e.label.as_str()).or_default() += 1;
            }
            let mut pool: Vec<String> = count
                .iter()
                .filter(|(_, &c)| c == 1)
                .map(|(l, _)| l.to_string())
                .collect();
            let mut rng =
                ChaCha8Rng::seed_from_u64(mix_seed(config.seed, &[STREAM_H2_EXTRAS, p as u64]));
            pool.shuffle(&mut rng);
            if pool.len() < config.max_extra_objects {
                continue;
            }
            let extras: Vec<String> = pool[..config.max_extra_objects].to_vec();
            let targets: BTreeSet<String> = inside
                .iter()
                .filter(|e| e.kind == EntityKind::Object && !extras.contains(&e.label))
                .map(|e| e.label.clone())
                .collect();
            if targets.is_empty() {
                continue;
            }
            return Ok(Arena {
                floor_plan: plan.clone(),
                trial_id: trial.trial_id.clone(),
                placement: p,
                members,
                extras,
                targets: targets.into_iter().collect(),
            });
        }
    }
    Err(EvalError::NoH2Arena {
        plans: plans.join(", "),
        extra_objects: config.max_extra_objects,
    })
}

/// The scene restricted to the given labels at the sub-map's waypoints (relations among kept
/// entities only; false positives drawn from the kept labels).
fn restrict(scene: &Scene, members: &[usize], labels: &BTreeSet<&str>) -> Scene {
    let keep: Vec<usize> = (0..scene.entities.len())
        .filter(|&i| {
            let e = &scene.entities[i];
            labels.contains(e.label.as_str()) && e.waypoint.is_some_and(|w| members.contains(&w))
        })
        .collect();
    let mut new_index = vec![usize::MAX; scene.entities.len()];
    for (k, &i) in keep.iter().enumerate() {
        new_index[i] = k;
    }
    let relations = scene
        .relations
        .iter()
        .filter(|r| new_index[r.subject] != usize::MAX && new_index[r.object] != usize::MAX)
        .map(|r| SceneRelation {
            subject: new_index[r.subject],
            predicate: r.predicate,
            object: new_index[r.object],
        })
        .collect();
    Scene {
        floor_plan: scene.floor_plan.clone(),
        room_type: scene.room_type,
        trial_id: scene.trial_id.clone(),
        entities: keep.iter().map(|&i| scene.entities[i].clone()).collect(),
        relations,
        labels: labels.iter().map(|l| l.to_string()).collect(),
    }
}

fn sub_graph(map: &SubMap) -> Result<WaypointGraph, EvalError> {
    let n = map.len();
    WaypointGraph::new(
        map.members.iter().map(|w| format!("l{w}")).collect(),
        (0..n).map(|i| map.neighbours(i)).collect(),
        (0..n)
            .map(|i| (0..n).map(|j| map.distance_m(i, j)).collect())
            .collect(),
    )
    .map_err(|source| EvalError::Model {
        floor_plan: "H-2 sub-map".into(),
        source,
    })
}

/// The uniform POMDP with k extra objects: full belief over `S^E x X^k x S^R`, joint
/// observations, the robot's known position conditioned on after every update.
fn run_joint(
    ep: &Episode,
    solved: &Solved,
    map: &SubMap,
    extras: &[String],
) -> Result<TrialOutcome, EvalError> {
    let (setup, scene, truth, target, seed) =
        (ep.setup, ep.scenes[0], ep.truth, ep.target, ep.seed);
    let start = ep.starts[0];
    let n = map.len();
    let model = &solved.model;
    let pomdp = model.pomdp();
    let belief_err = |source| EvalError::Belief {
        floor_plan: scene.floor_plan.clone(),
        source,
    };
    let model_err = |source| EvalError::Model {
        floor_plan: scene.floor_plan.clone(),
        source,
    };
    let mut b = model
        .full_belief(&vec![1.0 / n as f64; n], start)
        .map_err(model_err)?;
    let mut robot = SimRobot::new(
        &setup.detector,
        scene,
        map,
        "r1",
        target,
        start,
        seed,
        Motion::of(&solved.params),
    )?;
    robot.look();
    let mut steps = Vec::new();
    let mut reported = None;
    for _ in 0..step_limit(n) {
        let r = robot.at();
        let a = solved.policy.action(&b)?;
        let action = model
            .decode_action_at(a, r)
            .ok_or(sarp_agent::AgentError::UnknownAction { action: a })?;
        let j = match action {
            SearchAction::Report(j) => {
                steps.push(Step {
                    robot: 0,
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
        let m = robot.go(j);
        let image = robot.look();
        let at = robot.at();
        let flags: Vec<bool> = std::iter::once(target)
            .chain(extras.iter().map(String::as_str))
            .map(|l| map.detected_at(&image, l, at))
            .collect();
        steps.push(Step {
            robot: 0,
            report: false,
            waypoint: j,
            from: r,
            to: at,
            cost: m.cost,
            distance_m: m.distance_m,
            detected: Some(flags[0]),
        });
        let z = model
            .observation(&flags, at)
            .ok_or(EvalError::JointObservation {
                flags: flags.len(),
                at,
            })?;
        let next = sarp_pomdp::belief::update(pomdp, &b, model.go(j), z).map_err(belief_err)?;
        // The robot is localised: keep the states with the robot where it is.
        let mut dense = vec![0.0; pomdp.num_states()];
        let mut norm = 0.0;
        for (s, p) in next.iter() {
            if s < model.terminal() && s % n == at {
                dense[s] = p;
                norm += p;
            }
        }
        if norm <= 0.0 {
            return Err(belief_err(sarp_pomdp::belief::BeliefError::ZeroBias));
        }
        for v in &mut dense {
            *v /= norm;
        }
        b = sarp_pomdp::SparseVec::from_dense(&dense);
    }
    Ok(finish(Method::Uniform, steps, reported, truth))
}

/// Runs H-2 for k = 0 ..= max_extra_objects. `progress(done, total)` after each trial.
pub fn run_h2(
    setup: &Setup,
    config: &H2Config,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<H2Result, EvalError> {
    if setup.config.first_look == Some(sarp_agent::FirstLook::Use) {
        // The joint model's baseline acts before it observes, as the paper's loop does; a
        // first look for SARP alone would not compare like with like.
        return Err(EvalError::Option {
            name: "first-look".into(),
            value: "use".into(),
            message: "H-2 reproduces the paper's loop, whose joint baseline has no first look; \
                      use skip (its default)"
                .into(),
        });
    }
    let arena = find_arena(setup, config)?;
    let full = setup.world.waypoints(&arena.floor_plan)?;
    let map = SubMap::new(full, arena.members.clone());
    let graph = sub_graph(&map)?;
    let trial = setup
        .world
        .trials(&arena.floor_plan)
        .nth(arena.placement)
        .ok_or_else(|| EvalError::NoTrials(arena.floor_plan.clone()))?;
    let scene = setup.world.scene_of(trial)?;
    let cache = Cache {
        slots: Mutex::new(HashMap::new()),
        times: Mutex::new(BTreeMap::new()),
    };
    let budget = setup.config.solve;
    let sub_index = |w: usize| arena.members.iter().position(|&m| m == w);
    let total = (config.max_extra_objects + 1) * config.trials;
    let done = std::sync::atomic::AtomicUsize::new(0);
    let mut rows = Vec::new();
    for k in 0..=config.max_extra_objects {
        let extras = &arena.extras[..k];
        let detectors: Vec<ObjectDetector> = extras
            .iter()
            .map(|l| {
                let (t, f) = setup.quantised_rates(l);
                ObjectDetector {
                    tpr: f64::from(t) * crate::setup::RATE_QUANTUM_TPR,
                    fpr: f64::from(f) * crate::setup::RATE_QUANTUM_FPR,
                }
            })
            .collect();
        let outcomes: Vec<(TrialOutcome, TrialOutcome)> = (0..config.trials as u64)
            .into_par_iter()
            .map(|i| -> Result<_, EvalError> {
                let mut rng =
                    ChaCha8Rng::seed_from_u64(mix_seed(config.seed, &[STREAM_H2_TRIAL, i]));
                let target = arena.targets[rng.gen_range(0..arena.targets.len())].clone();
                let start = rng.gen_range(0..map.len());
                let seed = mix_seed(config.seed, &[STREAM_H2_SEED, i]);
                let mut labels: BTreeSet<&str> = extras.iter().map(String::as_str).collect();
                labels.insert(target.as_str());
                let world = restrict(&scene, &arena.members, &labels);
                let truth: Vec<usize> = world
                    .entities
                    .iter()
                    .filter(|e| e.label == target)
                    .filter_map(|e| e.waypoint.and_then(sub_index))
                    .collect::<BTreeSet<_>>()
                    .into_iter()
                    .collect();
                let q = setup.quantised_rates(&target);
                let mut params = setup.params(full, q, start);
                params.start = start;
                let joint = cache.get((k, q.0, q.1, start), true, || {
                    Ok(solve_model(
                        &graph,
                        params.clone(),
                        &detectors,
                        &arena.floor_plan,
                        &budget,
                    )?)
                })?;
                let single = cache.get((usize::MAX, q.0, q.1, start), false, || {
                    Ok(solve_model(
                        &graph,
                        params.clone(),
                        &[],
                        &arena.floor_plan,
                        &budget,
                    )?)
                })?;
                let ep = Episode {
                    setup,
                    scenes: vec![&world],
                    truth: &truth,
                    target: &target,
                    starts: vec![start],
                    seed,
                    plan: single,
                    graph: None,
                    coordination: sarp_agent::Coordination::None,
                    // The paper's loop (`use` is refused above).
                    first_look: sarp_agent::FirstLook::Skip,
                    turn_order: setup.config.turn_order,
                };
                let uniform = run_joint(&ep, &joint, &map, extras)?;
                let sarp = run_episode(&ep, &map, AgentSpec::Sarp { carry_bias: false }, None)?;
                progress(
                    done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1,
                    total,
                );
                Ok((uniform, sarp))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let us: Vec<&TrialOutcome> = outcomes.iter().map(|o| &o.0).collect();
        let ss: Vec<&TrialOutcome> = outcomes.iter().map(|o| &o.1).collect();
        let times = cache
            .times
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone();
        let mean = |v: Option<&Vec<f64>>| {
            v.filter(|v| !v.is_empty())
                .map_or(0.0, |v| v.iter().sum::<f64>() / v.len() as f64)
        };
        let n = map.len();
        rows.push(H2Row {
            k,
            extra_objects: extras.to_vec(),
            uniform_states: n.pow(k as u32 + 1) * n + 1,
            uniform: summarise(&us),
            sarp: summarise(&ss),
            uniform_solve_s: mean(times.get(&(true, k))),
            sarp_solve_s: mean(times.get(&(false, usize::MAX))),
            uniform_solves: times.get(&(true, k)).map_or(0, Vec::len),
            sarp_solves: times.get(&(false, usize::MAX)).map_or(0, Vec::len),
        });
    }
    Ok(H2Result {
        floor_plan: arena.floor_plan,
        trial_id: arena.trial_id,
        locations: arena.members,
        extra_objects: arena.extras,
        targets: arena.targets,
        trials: config.trials,
        seed: config.seed,
        rows,
    })
}

impl H2Result {
    pub fn to_text(&self) -> String {
        let mut s = format!(
            "H-2 on {} (placement {}), locations {:?}, {} trials per k\n",
            self.floor_plan, self.trial_id, self.locations, self.trials
        );
        s.push_str(&format!(
            "{:>2} {:>7} | {:>22} {:>7} {:>9} | {:>22} {:>7} {:>9} | extra objects\n",
            "k",
            "states",
            "Uniform cost (std)",
            "success",
            "solve s",
            "SARP cost (std)",
            "success",
            "solve s"
        ));
        for r in &self.rows {
            s.push_str(&format!(
                "{:>2} {:>7} | {:>22} {:>7.2} {:>9.3} | {:>22} {:>7.2} {:>9.3} | {}\n",
                r.k,
                r.uniform_states,
                format!("{:.1} ({:.1})", r.uniform.cost_mean, r.uniform.cost_std),
                r.uniform.success_rate,
                r.uniform_solve_s,
                format!("{:.1} ({:.1})", r.sarp.cost_mean, r.sarp.cost_std),
                r.sarp.success_rate,
                r.sarp_solve_s,
                r.extra_objects.join(" ")
            ));
        }
        s
    }

    pub fn to_csv(&self) -> String {
        let mut s = String::from(
            "k,method,states,trials,cost_mean,cost_std,success_rate,solve_s_mean,solves\n",
        );
        let n = self.locations.len();
        for r in &self.rows {
            for (m, c, t, ns, states) in [
                (
                    "uniform",
                    &r.uniform,
                    r.uniform_solve_s,
                    r.uniform_solves,
                    r.uniform_states,
                ),
                ("sarp", &r.sarp, r.sarp_solve_s, r.sarp_solves, n * n + 1),
            ] {
                s.push_str(&format!(
                    "{},{m},{states},{},{:.4},{:.4},{:.4},{:.4},{ns}\n",
                    r.k, c.trials, c.cost_mean, c.cost_std, c.success_rate, t
                ));
            }
        }
        s
    }

    /// Writes `h2.txt`, `h2.csv`, `h2.json` and `h2.svg` into `dir`.
    pub fn write_all(&self, dir: &std::path::Path) -> Result<(), EvalError> {
        let out = crate::results_dir::ResultsDir::create(dir)?;
        let write = |name: &str, text: String| out.write(name, text);
        write("h2.txt", self.to_text())?;
        write("h2.csv", self.to_csv())?;
        write(
            "h2.json",
            serde_json::to_string_pretty(self).unwrap_or_default(),
        )?;
        crate::plot::h2_svg(self, &out.path("h2.svg"))
    }
}
