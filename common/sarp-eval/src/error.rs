//! The crate's one error type: every failure names the floor plan, target, file or line at fault.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    World(#[from] sarp_world::WorldError),
    #[error(transparent)]
    Fusion(#[from] sarp_fusion::FusionError),
    #[error("POMDP model of {floor_plan}: {source}")]
    Model {
        floor_plan: String,
        #[source]
        source: sarp_pomdp::target_search::TargetSearchError,
    },
    #[error("solving the POMDP of {floor_plan}: {source}")]
    Solve {
        floor_plan: String,
        #[source]
        source: sarp_pomdp::solver::SolveError,
    },
    #[error("policy: {0}")]
    Policy(#[from] sarp_pomdp::policy::PolicyError),
    #[error("belief update in {floor_plan}: {source}")]
    Belief {
        floor_plan: String,
        #[source]
        source: sarp_pomdp::belief::BeliefError,
    },
    #[error("context inference: {0}")]
    Inference(#[from] sarp_context::InferenceError),
    #[error("scene-graph dataset: {0}")]
    Dataset(#[from] sarp_context::DatasetError),
    #[error("floor plan {floor_plan} has no object of type {target:?} that a waypoint sees; valid targets include {}", examples.join(", "))]
    UnknownTarget {
        floor_plan: String,
        target: String,
        examples: Vec<String>,
    },
    #[error("floor plan {0} has no trial placement (in the placements file) with a valid target")]
    NoTrials(String),
    #[error("{}: {message}", path.display())]
    ObjectTypes { path: PathBuf, message: String },
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("plot {}: {message}", path.display())]
    Plot { path: PathBuf, message: String },
    #[error(transparent)]
    Agent(#[from] sarp_agent::AgentError),
    #[error(transparent)]
    Sim(#[from] sarp_sim::SimError),
    #[error("start waypoint {start} out of range: {floor_plan} has {waypoints} waypoints")]
    Start {
        floor_plan: String,
        start: usize,
        waypoints: usize,
    },
    #[error("a trial needs at least one robot")]
    NoRobots,
    #[error("CORPP's prior needs a whole floor plan's waypoints, not a sub-map")]
    CorppNeedsFloorPlan,
    #[error("no floor plan among {plans} has three waypoints with {extra_objects} single-instance objects and a target")]
    NoH2Arena { plans: String, extra_objects: usize },
    #[error(
        "the joint observation of {flags} detection flags at waypoint {at} is not in the H-2 model"
    )]
    JointObservation { flags: usize, at: usize },
    #[error("--threads must be at least 1")]
    ZeroThreads,
    #[error("thread pool of {threads}: {source}")]
    ThreadPool {
        threads: usize,
        #[source]
        source: rayon::ThreadPoolBuildError,
    },
    #[error("{}: {source}", path.display())]
    Vg {
        path: PathBuf,
        #[source]
        source: sarp_context::vg::VgError,
    },
    #[error("--{name} {value}: {message}")]
    Option {
        name: String,
        value: String,
        message: String,
    },
    #[error("--prior-mix {0} must be in [0, 1]")]
    PriorMix(f64),
    #[error("the {0} dataset was named but not given to Setup::from_parts")]
    MissingDataset(&'static str),
    #[error("no method to run")]
    NoMethods,
}
