//! Everything the trials share, loaded once: the world, the simulated detector and its measured
//! rates, the scene-graph dataset `D`, CORPP's rules, and the agent's [`Planner`] (the model
//! parameters and the cache of solved policies, `sarp_agent::cache`).

use crate::corpp::{CorppRules, OBJECT_TYPES_FILE};
use crate::error::EvalError;
use sarp_agent::{DetectorRates, ModelConfig, Planner};
use sarp_context::SceneGraphDataset;
use sarp_pomdp::target_search::TargetSearchParams;
use sarp_world::{ClassRates, DataDir, DatasetConfig, DetectorModel, WaypointMap, World};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;

pub use sarp_agent::{
    solve_model, waypoint_graph, CostUnit, SolveBudget, SolveStats, Solved, RATE_QUANTUM_FPR,
    RATE_QUANTUM_TPR,
};

/// The evaluation keeps every policy it solves (Table I needs about 500).
const EVAL_POLICY_CACHE_CAP: usize = 1 << 16;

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
    /// The Markov network and potentials behind `lambda`.
    pub context: sarp_context::ContextOptions,
}

impl Default for SetupConfig {
    fn default() -> Self {
        Self {
            data_dir: None,
            placements: None,
            training_trials_per_scene: Some(sarp_sim::training::TRAINING_TRIALS_PER_SCENE),
            training_seed: 1,
            detector: DetectorModel::default(),
            cost_unit: CostUnit::MeanNeighbourDistance,
            solve: SolveBudget::default(),
            p_move: 0.95,
            context: sarp_context::ContextOptions::default(),
        }
    }
}

/// The shared state of an evaluation.
#[derive(Debug)]
pub struct Setup {
    pub world: Arc<World>,
    pub detector: DetectorModel,
    /// Per-label detector rates measured on the training floor plans.
    pub rates: BTreeMap<String, ClassRates>,
    pub dataset: Arc<SceneGraphDataset>,
    pub rules: CorppRules,
    pub config: SetupConfig,
    /// Model parameters and the policy cache, as the policy service has them.
    pub planner: Arc<Planner>,
}

impl SetupConfig {
    /// The model parameters of the agent.
    pub fn model(&self) -> ModelConfig {
        ModelConfig {
            cost_unit: self.cost_unit,
            p_move: self.p_move,
            solve: self.solve,
        }
    }

    /// The training images' configuration (detector rates and `D`).
    pub fn training(&self) -> DatasetConfig {
        DatasetConfig {
            trials_per_scene: self.training_trials_per_scene,
            seed: self.training_seed,
            model: self.detector.clone(),
        }
    }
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
        config.model().validate()?;
        let training = config.training();
        let rates = sarp_sim::training_rates(&world, &training)?;
        let dataset = sarp_sim::training_dataset(&world, &training)?;
        let planner = Planner::new(
            DetectorRates::new(rates.clone()),
            config.model(),
            EVAL_POLICY_CACHE_CAP,
        )?;
        Ok(Self {
            world: Arc::new(world),
            detector: config.detector.clone(),
            rates,
            dataset: Arc::new(dataset),
            rules,
            config,
            planner: Arc::new(planner),
        })
    }

    /// The measured (TPR, FPR) of a class (pooled for a class never present in training).
    pub fn raw_rates(&self, label: &str) -> (f64, f64) {
        self.planner.rates.raw(label)
    }

    /// The quantised rates the POMDP uses, as multiples of the quanta.
    pub fn quantised_rates(&self, label: &str) -> (u32, u32) {
        self.planner.quantised_rates(label)
    }

    /// The unit distance of `go` costs in a floor plan, in metres.
    pub fn unit_distance(&self, waypoints: &WaypointMap) -> f64 {
        self.planner.config.unit_distance(waypoints)
    }

    /// The model parameters of a target class in a floor plan, robot starting at `start`.
    pub fn params(
        &self,
        waypoints: &WaypointMap,
        q: (u32, u32),
        start: usize,
    ) -> TargetSearchParams {
        self.planner.params(waypoints, q, start)
    }

    /// The solved POMDP for (floor plan, quantised rates, start), from the cache or solved now.
    pub fn policy(
        &self,
        floor_plan: &str,
        q: (u32, u32),
        start: usize,
    ) -> Result<Arc<Solved>, EvalError> {
        let waypoints = self.world.waypoints(floor_plan)?;
        Ok(self.planner.policy(floor_plan, waypoints, q, start)?)
    }

    /// How many solves were done and how long they took, in total.
    pub fn solve_stats(&self) -> SolveStats {
        self.planner.solve_stats()
    }
}
