//! The target-search POMDP of one map and one target class (paper, "POMDP model"), built from
//! the detector rates measured on training floor plans, never from the simulator's constants.
//!
//! # Rates
//!
//! The POMDP depends on the map (waypoints, distances), the target class's detector rates and
//! the start waypoint (the solver explores the belief tree from the initial belief). Rates are
//! quantised ([`RATE_QUANTUM_TPR`], [`RATE_QUANTUM_FPR`]) so that one map needs a handful of
//! solves, not one per class; the quantised rates are also what the agents' Bayes updates use,
//! so model and update agree. FPRs are small and are quantised finer, with a floor, because an
//! FPR of 0 would make a false detection impossible in the model.
//!
//! # Cost unit
//!
//! `go_j` costs `10 x path distance / unit distance` (the paper: "the reward for all actions
//! go_i is -10"). [`CostUnit::MeanNeighbourDistance`] (the default) takes as unit the map's mean
//! distance between adjacent waypoints, so a typical move costs 10 as in the paper while longer
//! moves cost more; [`CostUnit::Metres`] uses a fixed length instead.
//!
//! # Budget
//!
//! Solves are capped by a backup budget ([`SolveBudget`]), not by wall-clock time, so that a
//! policy, and with it every trial, is the same whatever the machine's load or thread count.

use crate::error::AgentError;
use sarp_pomdp::target_search::{
    ObjectDetector, TargetSearchModel, TargetSearchParams, Termination, WaypointGraph,
    PAPER_LOOK_COST,
};
use sarp_pomdp::{AlphaPolicy, SolveOptions, SolveReport};
use sarp_world::{ClassRates, SearchMap};
use std::collections::BTreeMap;

/// TPRs are rounded to multiples of this.
pub const RATE_QUANTUM_TPR: f64 = 0.05;
/// FPRs are rounded to multiples of this, and at least this.
pub const RATE_QUANTUM_FPR: f64 = 0.01;

/// The length that one unit of `go` cost (10) stands for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CostUnit {
    /// The map's mean distance between adjacent waypoints.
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

/// What turns a map and a class's rates into a POMDP, besides the rates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelConfig {
    pub cost_unit: CostUnit,
    /// `go_j` success probability of the model (and of the simulated robot).
    pub p_move: f64,
    pub solve: SolveBudget,
    /// How a search ends: the paper's `terminate` at the robot's own waypoint (the default),
    /// or `report_j` for any waypoint (the older variant).
    pub termination: Termination,
    /// The cost of looking again where the robot stands (`go_i` at i): the paper's 10 by
    /// default, like every other `go`.
    pub look_cost: f64,
}

impl Default for ModelConfig {
    fn default() -> Self {
        Self {
            cost_unit: CostUnit::MeanNeighbourDistance,
            p_move: 0.95,
            solve: SolveBudget::default(),
            termination: Termination::Here,
            look_cost: PAPER_LOOK_COST,
        }
    }
}

impl ModelConfig {
    /// The model before the paper's termination and look cost were adopted (`report_j`
    /// anywhere, a look costs 1): the reference of older results.
    pub fn legacy() -> Self {
        Self {
            termination: Termination::Anywhere,
            look_cost: 1.0,
            ..Self::default()
        }
    }
}

impl ModelConfig {
    /// Rejects parameters no model can be built from.
    pub fn validate(&self) -> Result<(), AgentError> {
        if !(self.p_move > 0.0 && self.p_move <= 1.0) {
            return Err(AgentError::PMove(self.p_move));
        }
        if !(self.look_cost.is_finite() && self.look_cost >= 0.0) {
            return Err(AgentError::LookCost(self.look_cost));
        }
        if let CostUnit::Metres(u) = self.cost_unit {
            if !(u.is_finite() && u > 0.0) {
                return Err(AgentError::CostUnit(u));
            }
        }
        Ok(())
    }

    /// The unit distance of `go` costs on a map, in metres.
    pub fn unit_distance<M: SearchMap + ?Sized>(&self, waypoints: &M) -> f64 {
        match self.cost_unit {
            CostUnit::Metres(u) => u,
            CostUnit::MeanNeighbourDistance => {
                let mut sum = 0.0;
                let mut count = 0usize;
                for i in 0..waypoints.len() {
                    for j in waypoints.neighbours(i) {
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

    /// The model parameters of a class with quantised rates `q` on a map, robot starting at
    /// `start`.
    pub fn params<M: SearchMap + ?Sized>(
        &self,
        waypoints: &M,
        q: (u32, u32),
        start: usize,
    ) -> TargetSearchParams {
        let mut p = TargetSearchParams::new(
            f64::from(q.0) * RATE_QUANTUM_TPR,
            f64::from(q.1) * RATE_QUANTUM_FPR,
        );
        p.p_move = self.p_move;
        // The simulated robot is localised: observations carry its waypoint.
        p.observe_robot = true;
        p.unit_distance = self.unit_distance(waypoints);
        p.start = start;
        p.termination = self.termination;
        p.stay_cost = self.look_cost;
        p
    }
}

/// Per-class detector rates measured on the training floor plans.
#[derive(Debug, Clone, Default)]
pub struct DetectorRates {
    pub per_class: BTreeMap<String, ClassRates>,
    pooled: ClassRates,
}

impl DetectorRates {
    pub fn new(per_class: BTreeMap<String, ClassRates>) -> Self {
        let mut pooled = ClassRates::default();
        for r in per_class.values() {
            pooled.present += r.present;
            pooled.detected_present += r.detected_present;
            pooled.absent += r.absent;
            pooled.detected_absent += r.detected_absent;
        }
        Self { per_class, pooled }
    }

    /// The measured (TPR, FPR) of a class; a class never present in training (no counts) gets
    /// the rates pooled over all classes.
    pub fn raw(&self, label: &str) -> (f64, f64) {
        match self.per_class.get(label) {
            Some(r) if r.present > 0 => (r.tpr(), r.fpr()),
            _ => (self.pooled.tpr(), self.pooled.fpr()),
        }
    }

    /// The quantised rates the POMDP uses, as multiples of the quanta.
    pub fn quantised(&self, label: &str) -> (u32, u32) {
        let (tpr, fpr) = self.raw(label);
        let t = (tpr / RATE_QUANTUM_TPR).round().clamp(1.0, 19.0) as u32;
        let f = (fpr / RATE_QUANTUM_FPR).round().clamp(1.0, 50.0) as u32;
        (t, f)
    }

    /// The quantised rates as an H-2 extra-object detector.
    pub fn object_detector(&self, label: &str) -> ObjectDetector {
        let (t, f) = self.quantised(label);
        ObjectDetector {
            tpr: f64::from(t) * RATE_QUANTUM_TPR,
            fpr: f64::from(f) * RATE_QUANTUM_FPR,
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

/// The POMDP crate's waypoint graph of a map's locations.
pub fn waypoint_graph<M: SearchMap + ?Sized>(
    w: &M,
    map: &str,
) -> Result<WaypointGraph, AgentError> {
    let n = w.len();
    WaypointGraph::new(
        (0..n).map(|i| format!("l{i}")).collect(),
        (0..n).map(|i| w.neighbours(i)).collect(),
        (0..n)
            .map(|i| (0..n).map(|j| w.distance_m(i, j)).collect())
            .collect(),
    )
    .map_err(|source| AgentError::Model {
        map: map.to_string(),
        source,
    })
}

/// The solver's lower-bound policy plus, for every `report_j`, the exact value vector of
/// "report j now" (`R(s, report_j)`, then the terminal state's 0). Adding exact values of real
/// policies keeps the set a valid lower bound and only changes the action where reporting is
/// better. The solver now keeps its blind-policy vectors (which include these), so on the
/// shipped budgets this changes no action; it stays because it is cheap and guarantees that a
/// belief certain of the target reports even where the solver's belief tree never went.
fn with_report_vectors(
    model: &TargetSearchModel,
    policy: AlphaPolicy,
) -> Result<AlphaPolicy, AgentError> {
    let pomdp = model.pomdp();
    let mut vectors = policy.vectors().to_vec();
    // Under the paper's termination every `report(j)` is the one `terminate` action.
    let reports: std::collections::BTreeSet<usize> = (0..model.num_waypoints())
        .map(|j| model.report(j))
        .collect();
    for a in reports {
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
    objects: &[ObjectDetector],
    map: &str,
    budget: &SolveBudget,
) -> Result<Solved, AgentError> {
    let model =
        TargetSearchModel::build_with_objects(graph, &params, objects).map_err(|source| {
            AgentError::Model {
                map: map.to_string(),
                source,
            }
        })?;
    let opts = SolveOptions {
        precision: budget.precision,
        max_backups: Some(budget.max_backups),
        time_limit: None,
        ..SolveOptions::default()
    };
    let (policy, report) = model.solve(&opts).map_err(|source| AgentError::Solve {
        map: map.to_string(),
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
