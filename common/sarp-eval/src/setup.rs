//! Everything the trials share, loaded once: the world, the simulated detector and its measured
//! rates, the scene-graph dataset `D`, CORPP's rules, and the cache of solved policies.
//!
//! # Policies and their cache
//!
//! The POMDP of a trial depends on the floor plan (waypoints, distances), the target class's
//! detector rates and the start waypoint (the solver explores the belief tree from the initial
//! belief, the robot's start being part of it). The rates are quantised ([`RATE_QUANTUM_TPR`],
//! [`RATE_QUANTUM_FPR`]) so that one floor plan needs a handful of solves, not one per class;
//! the quantised rates are also what the agents' Bayes updates use, so model and update agree.
//! FPRs are small (a few percent) and are quantised finer, with a floor, because an FPR of 0
//! would make a false detection impossible in the model.
//!
//! Solves are capped by a backup budget ([`SolveBudget`]), not by wall-clock time, so that a
//! policy, and with it every trial, is the same whatever the machine's load or thread count.
//! Each key is solved once, by whichever thread asks first; others wait for it.
//!
//! # Cost unit
//!
//! algorithm.md: `go_j` costs `10 x path distance / unit distance`; the paper: "the reward for
//! all actions go_i is -10". [`CostUnit::MeanNeighbourDistance`] (the default) takes as unit the
//! floor plan's mean distance between adjacent waypoints, so a typical move costs 10 as in the
//! paper while longer moves cost more; [`CostUnit::Metres`] uses a fixed length instead.

use crate::corpp::{CorppRules, OBJECT_TYPES_FILE};
use crate::error::EvalError;
use sarp_context::SceneGraphDataset;
use sarp_pomdp::target_search::{TargetSearchModel, TargetSearchParams, WaypointGraph};
use sarp_pomdp::{AlphaPolicy, SolveOptions, SolveReport};
use sarp_world::split::{floor_plans_of, Split};
use sarp_world::{ClassRates, DataDir, DatasetConfig, DetectorModel, WaypointMap, World};
use std::collections::{BTreeMap, HashMap};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// TPRs are rounded to multiples of this.
pub const RATE_QUANTUM_TPR: f64 = 0.05;
/// FPRs are rounded to multiples of this, and at least this.
pub const RATE_QUANTUM_FPR: f64 = 0.01;

/// The length that one unit of `go` cost (10) stands for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CostUnit {
    /// The floor plan's mean distance between adjacent waypoints.
    MeanNeighbourDistance,
    /// A fixed length in metres.
    Metres(f64),
}

/// The deterministic budget of one offline solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveBudget {
    pub max_backups: u64,
    /// Stop earlier when the bounds at the initial belief are this close.
    pub precision: f64,
}

impl Default for SolveBudget {
    fn default() -> Self {
        Self {
            max_backups: 1000,
            precision: 0.5,
        }
    }
}

/// How to build a [`Setup`].
#[derive(Debug, Clone, PartialEq)]
pub struct SetupConfig {
    /// `None`: `SARP_DATA_DIR`, then `../shared/data`.
    pub data_dir: Option<PathBuf>,
    /// Another placements file (same schema as ALFRED's); `None`: the data directory's.
    pub placements: Option<PathBuf>,
    /// Trials per training floor plan used for the detector rates and for `D` (`None`: all).
    pub training_trials_per_scene: Option<usize>,
    /// Seed of the training images (rates and `D`).
    pub training_seed: u64,
    pub detector: DetectorModel,
    pub cost_unit: CostUnit,
    pub solve: SolveBudget,
    /// `go_j` success probability of the model and of the simulated robot.
    pub p_move: f64,
}

impl Default for SetupConfig {
    fn default() -> Self {
        Self {
            data_dir: None,
            placements: None,
            training_trials_per_scene: Some(20),
            training_seed: 1,
            detector: DetectorModel::default(),
            cost_unit: CostUnit::MeanNeighbourDistance,
            solve: SolveBudget::default(),
            p_move: 0.95,
        }
    }
}

/// A solved target-search POMDP.
#[derive(Debug)]
pub struct Solved {
    pub model: TargetSearchModel,
    pub policy: AlphaPolicy,
    pub report: SolveReport,
    pub params: TargetSearchParams,
}

type PolicyKey = (String, u32, u32, usize);
type Slot = Arc<Mutex<Option<Arc<Solved>>>>;

/// Totals of the offline solves done so far.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SolveStats {
    pub solves: usize,
    pub seconds: f64,
}

/// The shared state of an evaluation.
#[derive(Debug)]
pub struct Setup {
    pub world: World,
    pub detector: DetectorModel,
    /// Per-label detector rates measured on the training floor plans.
    pub rates: BTreeMap<String, ClassRates>,
    pub dataset: SceneGraphDataset,
    pub rules: CorppRules,
    pub config: SetupConfig,
    pooled_rates: ClassRates,
    cache: Mutex<HashMap<PolicyKey, Slot>>,
    stats: Mutex<SolveStats>,
}

impl Setup {
    /// Loads the data directory and measures everything on the training floor plans.
    pub fn load(config: SetupConfig) -> Result<Self, EvalError> {
        let dir = DataDir::resolve(config.data_dir.clone())?;
        let world = match &config.placements {
            Some(p) => World::load_with_placements(&dir, p)?,
            None => World::load(&dir)?,
        };
        let rules = CorppRules::load(&dir.path().join(OBJECT_TYPES_FILE))?;
        Self::from_parts(world, rules, config)
    }

    /// Builds from an already loaded world (tests, tools that load once).
    pub fn from_parts(
        world: World,
        rules: CorppRules,
        config: SetupConfig,
    ) -> Result<Self, EvalError> {
        if !(config.p_move > 0.0 && config.p_move <= 1.0) {
            return Err(EvalError::Config(format!(
                "p_move {} must be in (0, 1]",
                config.p_move
            )));
        }
        if let CostUnit::Metres(u) = config.cost_unit {
            if !(u.is_finite() && u > 0.0) {
                return Err(EvalError::Config(format!(
                    "cost unit {u} m must be positive"
                )));
            }
        }
        let train = floor_plans_of(world.layouts(), Split::Train);
        let rates = sarp_world::measure_rates(
            &world,
            &train,
            &config.detector,
            config.training_trials_per_scene,
            config.training_seed,
        )?;
        let images = sarp_world::build_dataset(
            &world,
            &DatasetConfig {
                trials_per_scene: config.training_trials_per_scene,
                seed: config.training_seed,
                model: config.detector.clone(),
            },
        )?;
        let mut dataset = SceneGraphDataset::new();
        for im in &images {
            dataset.push_image(&im.labels, &im.triplets)?;
        }
        let mut pooled_rates = ClassRates::default();
        for r in rates.values() {
            pooled_rates.present += r.present;
            pooled_rates.detected_present += r.detected_present;
            pooled_rates.absent += r.absent;
            pooled_rates.detected_absent += r.detected_absent;
        }
        Ok(Self {
            world,
            detector: config.detector.clone(),
            rates,
            dataset,
            rules,
            config,
            pooled_rates,
            cache: Mutex::new(HashMap::new()),
            stats: Mutex::new(SolveStats::default()),
        })
    }

    /// The measured (TPR, FPR) of a class; a class never present in training (no counts) gets
    /// the rates pooled over all classes.
    pub fn raw_rates(&self, label: &str) -> (f64, f64) {
        match self.rates.get(label) {
            Some(r) if r.present > 0 => (r.tpr(), r.fpr()),
            _ => (self.pooled_rates.tpr(), self.pooled_rates.fpr()),
        }
    }

    /// The quantised rates the POMDP uses, as multiples of the quanta.
    pub fn quantised_rates(&self, label: &str) -> (u32, u32) {
        let (tpr, fpr) = self.raw_rates(label);
        let t = (tpr / RATE_QUANTUM_TPR).round().clamp(1.0, 19.0) as u32;
        let f = (fpr / RATE_QUANTUM_FPR).round().clamp(1.0, 50.0) as u32;
        (t, f)
    }

    /// The unit distance of `go` costs in a floor plan, in metres.
    pub fn unit_distance(&self, waypoints: &WaypointMap) -> f64 {
        match self.config.cost_unit {
            CostUnit::Metres(u) => u,
            CostUnit::MeanNeighbourDistance => {
                let mut sum = 0.0;
                let mut count = 0usize;
                for i in 0..waypoints.len() {
                    for &j in waypoints.neighbours(i) {
                        sum += waypoints.distance_m(i, j);
                        count += 1;
                    }
                }
                if count == 0 || sum <= 0.0 {
                    1.0
                } else {
                    sum / count as f64
                }
            }
        }
    }

    /// The model parameters of a target class in a floor plan, robot starting at `start`.
    pub fn params(
        &self,
        waypoints: &WaypointMap,
        q: (u32, u32),
        start: usize,
    ) -> TargetSearchParams {
        let mut p = TargetSearchParams::new(
            f64::from(q.0) * RATE_QUANTUM_TPR,
            f64::from(q.1) * RATE_QUANTUM_FPR,
        );
        p.p_move = self.config.p_move;
        // The simulated robot is localised: observations carry its waypoint.
        p.observe_robot = true;
        p.unit_distance = self.unit_distance(waypoints);
        p.start = start;
        p
    }

    /// The solved POMDP for (floor plan, quantised rates, start), from the cache or solved now.
    pub fn policy(
        &self,
        floor_plan: &str,
        q: (u32, u32),
        start: usize,
    ) -> Result<Arc<Solved>, EvalError> {
        let key = (floor_plan.to_string(), q.0, q.1, start);
        let slot = {
            let mut cache = self.cache.lock().unwrap_or_else(|e| e.into_inner());
            cache.entry(key).or_default().clone()
        };
        let mut guard = slot.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(s) = guard.as_ref() {
            return Ok(s.clone());
        }
        let waypoints = self.world.waypoints(floor_plan)?;
        let graph = waypoint_graph(waypoints, floor_plan)?;
        let params = self.params(waypoints, q, start);
        let t0 = Instant::now();
        let solved = Arc::new(solve_model(
            &graph,
            params,
            &[],
            floor_plan,
            &self.config.solve,
        )?);
        {
            let mut st = self.stats.lock().unwrap_or_else(|e| e.into_inner());
            st.solves += 1;
            st.seconds += t0.elapsed().as_secs_f64();
        }
        *guard = Some(solved.clone());
        Ok(solved)
    }

    /// How many solves were done and how long they took, in total.
    pub fn solve_stats(&self) -> SolveStats {
        *self.stats.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// The POMDP crate's waypoint graph of a floor plan's waypoints.
pub fn waypoint_graph(w: &WaypointMap, floor_plan: &str) -> Result<WaypointGraph, EvalError> {
    let n = w.len();
    WaypointGraph::new(
        (0..n).map(|i| format!("l{i}")).collect(),
        (0..n).map(|i| w.neighbours(i).to_vec()).collect(),
        (0..n)
            .map(|i| (0..n).map(|j| w.distance_m(i, j)).collect())
            .collect(),
    )
    .map_err(|source| EvalError::Model {
        floor_plan: floor_plan.to_string(),
        source,
    })
}

/// The solver's lower-bound policy plus, for every `report_j`, the exact value vector of
/// "report j now" (`R(s, report_j)`, then the terminal state's 0). Adding exact values of real
/// policies keeps the set a valid lower bound and only changes the action where reporting is
/// better. Without them, a belief certain of the target that the solver's belief tree never
/// reached can be left with only `go` vectors, and the agent looks forever (observed with a
/// 3,000-backup budget on FloorPlan212: b = 1.0 at the robot's waypoint, action `go`).
fn with_report_vectors(
    model: &TargetSearchModel,
    policy: AlphaPolicy,
) -> Result<AlphaPolicy, EvalError> {
    let pomdp = model.pomdp();
    let mut vectors = policy.vectors().to_vec();
    for j in 0..model.num_waypoints() {
        let a = model.report(j);
        vectors.push(sarp_pomdp::policy::AlphaVector {
            action: a,
            values: pomdp.rewards(a).to_vec(),
        });
    }
    Ok(AlphaPolicy::new(
        pomdp.num_states(),
        policy.action_names().to_vec(),
        vectors,
    )?)
}

/// Builds and solves a target-search model (optionally with H-2's extra objects).
pub fn solve_model(
    graph: &WaypointGraph,
    params: TargetSearchParams,
    objects: &[sarp_pomdp::target_search::ObjectDetector],
    floor_plan: &str,
    budget: &SolveBudget,
) -> Result<Solved, EvalError> {
    let model =
        TargetSearchModel::build_with_objects(graph, &params, objects).map_err(|source| {
            EvalError::Model {
                floor_plan: floor_plan.to_string(),
                source,
            }
        })?;
    let opts = SolveOptions {
        precision: budget.precision,
        max_backups: Some(budget.max_backups),
        time_limit: None,
        ..SolveOptions::default()
    };
    let (policy, report) = model.solve(&opts).map_err(|source| EvalError::Solve {
        floor_plan: floor_plan.to_string(),
        source,
    })?;
    let policy = with_report_vectors(&model, policy)?;
    Ok(Solved {
        model,
        policy,
        report,
        params,
    })
}
