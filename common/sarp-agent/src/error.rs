//! The agent's one error type: each variant names what was inconsistent.

use sarp_pomdp::belief::BeliefError;
use sarp_pomdp::policy::PolicyError;
use sarp_pomdp::solver::SolveError;
use sarp_pomdp::target_search::TargetSearchError;

#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    #[error("POMDP model of {map}: {source}")]
    Model {
        map: String,
        #[source]
        source: TargetSearchError,
    },
    #[error("solving the POMDP of {map}: {source}")]
    Solve {
        map: String,
        #[source]
        source: SolveError,
    },
    #[error("policy: {0}")]
    Policy(#[from] PolicyError),
    #[error("belief update: {0}")]
    Belief(#[from] BeliefError),
    #[error("the policy chose action {action}, which the model does not have")]
    UnknownAction { action: usize },
    #[error("waypoint {waypoint} is outside the map ({waypoints} waypoints)")]
    Waypoint { waypoint: usize, waypoints: usize },
    #[error("a task needs at least one robot and one start waypoint per robot ({robots} robots, {starts} starts)")]
    Robots { robots: usize, starts: usize },
    #[error("robot index {robot} is not in the task ({robots} robots)")]
    Robot { robot: usize, robots: usize },
    #[error("the prior has {entries} entries for {waypoints} waypoints")]
    Prior { entries: usize, waypoints: usize },
    #[error("lambda has {entries} entries for {waypoints} waypoints")]
    Lambda { entries: usize, waypoints: usize },
    #[error("the belief has {entries} entries for {locations} locations")]
    BeliefLength { entries: usize, locations: usize },
    #[error("building: {0}")]
    Building(String),
    #[error("method {method} needs {input}, and none was given")]
    MissingInput {
        method: &'static str,
        input: &'static str,
    },
    #[error("the observation has probability 0 under the belief")]
    ZeroProbability,
    #[error("p_move {0} must be in (0, 1]")]
    PMove(f64),
    #[error("look cost {0} must be a non-negative number")]
    LookCost(f64),
    #[error("cost unit {0} m must be positive and finite")]
    CostUnit(f64),
}
