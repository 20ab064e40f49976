//! Everything the trials share, loaded once: the world, the simulated detector and its measured
//! rates, the scene-graph dataset `D`, CORPP's rules, and the agent's [`Planner`] (the model
//! parameters and the cache of solved policies, `sarp_agent::cache`).

use crate::corpp::{CorppRules, OBJECT_TYPES_FILE};
use crate::error::EvalError;
use sarp_agent::{DetectorRates, ModelConfig, Planner};
use sarp_context::{ContextData, DatasetSource, DEFAULT_PRIOR_DATASET};
use sarp_pomdp::target_search::TargetSearchParams;
use sarp_pomdp::target_search::Termination;
use sarp_world::placements::{PlacementOptions, UnknownTypes};
use sarp_world::{
    DataDir, DatasetConfig, DetectorModel, Layouts, ObjectTypes, Placements, WaypointMap, World,
};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;

pub use sarp_agent::{
    solve_model, waypoint_graph, CostUnit, SolveBudget, SolveStats, Solved, RATE_QUANTUM_FPR,
    RATE_QUANTUM_TPR,
};

/// The default mixing weight of the context prior with a uniform belief.
pub const DEFAULT_PRIOR_MIX: f64 = 0.1;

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
    /// Where CALC phi's counts for the bias on detection (`lambda`) come from.
    pub dataset: DatasetSource,
    /// Where the context prior's (`lambda0`) counts come from. Its own option because the two
    /// do different work: the bias ranks waypoints within a room, the prior ranks the rooms
    /// of a building, and each dataset was chosen on the training floor plans for its job.
    pub prior_dataset: DatasetSource,
    /// How a search ends (the paper's `terminate` here, or `report_j` anywhere).
    pub termination: Termination,
    /// What looking again where the robot stands costs (the paper: 10).
    pub look_cost: f64,
    /// The context prior's mixing weight `e`: `b0 = (1 - e) normalise(lambda0) + e uniform`.
    pub prior_mix: f64,
    /// With `placements`: drop (and count) objects of types no table knows instead of failing.
    pub skip_unknown_types: bool,
    /// How the robots of a team trial share the decision.
    pub coordination: sarp_agent::Coordination,
    /// Whether the robots' first images update the belief. `None`: each experiment's own
    /// default, the paper's loop ([`FirstLook::Skip`]) for Table I and H-2 (which refuses
    /// `Use`: its joint baseline has no first look), every image ([`FirstLook::Use`]) for
    /// teams and buildings, as `sarp search` runs them.
    ///
    /// [`FirstLook::Skip`]: sarp_agent::FirstLook::Skip
    /// [`FirstLook::Use`]: sarp_agent::FirstLook::Use
    pub first_look: Option<sarp_agent::FirstLook>,
    /// The order of the robots' turns under sequential coordination (teams only).
    pub turn_order: sarp_agent::TurnOrder,
}

impl SetupConfig {
    /// Sets one named option from its command-line spelling (`sarp eval` and the examples
    /// share this list): `network` (paper|star), `potentials` (conditional|joint|literal),
    /// `termination` (here|anywhere), `look-cost` C, `detector` (ideal|yolo), `fp-relations`
    /// (true|false), `dataset` (views|vg), `prior-dataset` (views|vg), `prior-mix` E, `skip-unknown-types` (true|false),
    /// `coordination` (sequential|none), `first-look` (use|skip), `turn-order` (mass|task).
    pub fn set(&mut self, name: &str, value: &str) -> Result<(), EvalError> {
        let bad = |message: String| EvalError::Option {
            name: name.to_string(),
            value: value.to_string(),
            message,
        };
        let number = |v: &str| v.parse::<f64>().map_err(|e| bad(e.to_string()));
        let flag = |v: &str| v.parse::<bool>().map_err(|e| bad(e.to_string()));
        match name {
            "network" => self.context.topology = value.parse().map_err(bad)?,
            "potentials" => self.context.potentials = value.parse().map_err(bad)?,
            "termination" => self.termination = value.parse().map_err(bad)?,
            "look-cost" => self.look_cost = number(value)?,
            "detector" => {
                self.detector.regime = value.parse().map_err(bad)?;
            }
            "fp-relations" => self.detector.fp_relations = flag(value)?,
            "dataset" => self.dataset = value.parse().map_err(bad)?,
            "prior-dataset" => self.prior_dataset = value.parse().map_err(bad)?,
            "prior-mix" => self.prior_mix = number(value)?,
            "skip-unknown-types" => self.skip_unknown_types = flag(value)?,
            "coordination" => self.coordination = value.parse().map_err(bad)?,
            "first-look" => self.first_look = Some(value.parse().map_err(bad)?),
            "turn-order" => self.turn_order = value.parse().map_err(bad)?,
            _ => {
                return Err(bad(format!(
                    "unknown option; known: {}",
                    Self::OPTIONS.join(", ")
                )))
            }
        }
        Ok(())
    }

    /// The options [`SetupConfig::set`] knows.
    pub const OPTIONS: [&'static str; 13] = [
        "network",
        "potentials",
        "termination",
        "look-cost",
        "detector",
        "fp-relations",
        "dataset",
        "prior-dataset",
        "prior-mix",
        "skip-unknown-types",
        "coordination",
        "first-look",
        "turn-order",
    ];

    /// The set-up before the paper's network, termination, detector and dataset were adopted:
    /// the star network with joint potentials on the training views, `report_j` anywhere, a
    /// look costs 1, the ideal detector. The earlier results (`results/` says which) were made with it.
    pub fn legacy() -> Self {
        let model = ModelConfig::legacy();
        Self {
            detector: DetectorModel::default(),
            context: sarp_context::ContextOptions::legacy(),
            dataset: DatasetSource::Views,
            prior_dataset: DatasetSource::Views,
            termination: model.termination,
            look_cost: model.look_cost,
            ..Self::default()
        }
    }
}

impl Default for SetupConfig {
    fn default() -> Self {
        Self {
            data_dir: None,
            placements: None,
            training_trials_per_scene: Some(sarp_sim::training::TRAINING_TRIALS_PER_SCENE),
            training_seed: 1,
            detector: sarp_sim::default_training().model,
            cost_unit: CostUnit::MeanNeighbourDistance,
            solve: SolveBudget::default(),
            p_move: 0.95,
            context: sarp_context::ContextOptions::paper(),
            dataset: DatasetSource::Vg,
            prior_dataset: DEFAULT_PRIOR_DATASET,
            termination: ModelConfig::default().termination,
            look_cost: ModelConfig::default().look_cost,
            prior_mix: DEFAULT_PRIOR_MIX,
            skip_unknown_types: false,
            coordination: sarp_agent::Coordination::default(),
            first_look: None,
            turn_order: sarp_agent::TurnOrder::default(),
        }
    }
}

/// The shared state of an evaluation.
#[derive(Debug)]
pub struct Setup {
    pub world: Arc<World>,
    pub detector: DetectorModel,
    pub rules: CorppRules,
    pub config: SetupConfig,
    /// Model parameters, the detector rates measured on the training floor plans and the
    /// policy cache, as the policy service has them.
    pub planner: Arc<Planner>,
    /// The counts CALC phi reads for the bias: Visual Genome's, or `D` from the training views.
    pub context_data: Arc<ContextData>,
    /// The counts the context prior reads (`SetupConfig::prior_dataset`); the same `Arc` as
    /// `context_data` when both name one source.
    pub prior_data: Arc<ContextData>,
    /// Objects dropped from the placements file (`skip_unknown_types`), per type.
    pub skipped_types: BTreeMap<String, usize>,
}

impl SetupConfig {
    /// The model parameters of the agent.
    pub fn model(&self) -> ModelConfig {
        ModelConfig {
            cost_unit: self.cost_unit,
            p_move: self.p_move,
            solve: self.solve,
            termination: self.termination,
            look_cost: self.look_cost,
        }
    }

    /// Whether the bias or the prior counts from `source` (so that it must be loaded).
    fn uses(&self, source: DatasetSource) -> bool {
        self.dataset == source || self.prior_dataset == source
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
        let mut skipped = BTreeMap::new();
        let world = match &config.placements {
            // Placements from another source may name any type the AI2-THOR table knows.
            Some(p) => {
                let layouts = Layouts::load(&dir.layouts())?;
                let options = PlacementOptions {
                    object_types: Some(ObjectTypes::load_from_dir(&dir)?),
                    unknown_types: if config.skip_unknown_types {
                        UnknownTypes::Skip
                    } else {
                        UnknownTypes::Error
                    },
                };
                let placements = Placements::load_with(p, &layouts, &options)?;
                skipped = placements.skipped_types().clone();
                World::from_parts(layouts, placements)
            }
            None => World::load(&dir)?,
        };
        let rules = CorppRules::load(&dir.path().join(OBJECT_TYPES_FILE))?;
        let vg = if config.uses(DatasetSource::Vg) {
            Some(
                ContextData::vg_from_dir(dir.path()).map_err(|source| EvalError::Vg {
                    path: dir.path().join(sarp_context::VG_FILE),
                    source,
                })?,
            )
        } else {
            None
        };
        let mut setup = Self::from_parts(world, rules, config, vg)?;
        setup.skipped_types = skipped;
        Ok(setup)
    }

    /// Builds from an already loaded world (tests, tools that load once). `vg`: Visual
    /// Genome's counts, needed when `dataset` or `prior_dataset` is `vg`; `D` from the
    /// training floor plans' views is built here when either is `views`.
    pub fn from_parts(
        world: World,
        rules: CorppRules,
        config: SetupConfig,
        vg: Option<ContextData>,
    ) -> Result<Self, EvalError> {
        config.model().validate()?;
        if !(0.0..=1.0).contains(&config.prior_mix) {
            return Err(EvalError::PriorMix(config.prior_mix));
        }
        let training = config.training();
        let rates = sarp_sim::training_rates(&world, &training)?;
        let views = if config.uses(DatasetSource::Views) {
            Some(Arc::new(ContextData::Views(sarp_sim::training_dataset(
                &world, &training,
            )?)))
        } else {
            None
        };
        let vg = vg.map(Arc::new);
        let pick = |source: DatasetSource| match source {
            DatasetSource::Views => views.clone().ok_or(EvalError::MissingDataset("views")),
            DatasetSource::Vg => vg.clone().ok_or(EvalError::MissingDataset("vg")),
        };
        let context_data = pick(config.dataset)?;
        let prior_data = pick(config.prior_dataset)?;
        let planner = Planner::new(
            DetectorRates::new(rates),
            config.model(),
            EVAL_POLICY_CACHE_CAP,
        )?;
        Ok(Self {
            world: Arc::new(world),
            detector: config.detector.clone(),
            context_data,
            prior_data,
            rules,
            config,
            planner: Arc::new(planner),
            skipped_types: BTreeMap::new(),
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
