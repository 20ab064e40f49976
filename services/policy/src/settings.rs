//! The policy service's settings (`--service-config`), what it plans with, and its errors.

use sarp_agent::{Method, Planner};
use sarp_bus::BusError;
use sarp_world::World;
use std::sync::Arc;

/// Settings of the policy service (`--service-config`).
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PolicySettings {
    /// The agent: `sarp` (Algorithm 1), `sarp_carry_bias`, `sarp_prior` (SARP starting from
    /// the context prior of the graph the fleet already holds, when it holds one), `uniform`
    /// or `predefined`. CORPP needs its rules table and runs only in the evaluation.
    pub method: String,
    /// `sarp_prior`'s mixing weight `e`: `b0 = (1 - e) normalise(lambda0) + e uniform`.
    pub prior_mix: f64,
    /// Carry the context bias into later Bayes updates (same as `method: sarp_carry_bias`).
    pub carry_bias: bool,
    /// How the robots of a task share the decision: `sequential` (each on the belief after the
    /// earlier robots' looks) or `none` (all on the same belief).
    pub coordination: String,
    /// Whether each robot's first image, where it starts, updates the belief: `use` (the
    /// default), or `skip` (the paper's loop acts before it observes; Table I runs it so).
    pub first_look: String,
    /// Under `sequential` coordination, which robot of a round takes its turn first: `mass`
    /// (the default: the one whose proposed look holds the most belief, a report first) or
    /// `task` (robot 0 first).
    pub turn_order: String,
    /// Rounds before the task is given up; `None`: the agent's step limit (4 N + 10).
    pub max_rounds: Option<u32>,
    /// How long to wait for a robot's observation before it counts as lost (ms).
    pub observation_timeout_ms: u64,
    /// How long inference is asked to wait for fusion to fuse a round's images (ms), before it
    /// answers on the graph it has.
    pub fusion_timeout_ms: u64,
    /// How long to wait for inference's `lambda` (ms); without it the bias is skipped.
    pub likelihood_timeout_ms: u64,
    /// While a round waits for a robot's observation, its command is sent again this often
    /// (ms): a command or observation lost while a router was down is made good (the robot
    /// answers a repeated command with its observation again). 0: never.
    pub command_resend_ms: u64,
    /// How long a robot's liveliness token may be gone before the robot is lost (ms): a
    /// router restart takes every token away until the clients have reconnected.
    pub robot_lost_grace_ms: u64,
    /// Where the task journals go (`policy --state-dir DIR`, see [`journal`]): a restarted
    /// policy picks up the tasks it finds there. None: tasks live in memory only.
    pub state_dir: Option<std::path::PathBuf>,
}

impl Default for PolicySettings {
    fn default() -> Self {
        Self {
            method: "sarp".into(),
            prior_mix: 0.1,
            carry_bias: false,
            coordination: "sequential".into(),
            first_look: "use".into(),
            turn_order: "mass".into(),
            max_rounds: None,
            observation_timeout_ms: 20_000,
            fusion_timeout_ms: 3_000,
            likelihood_timeout_ms: 5_000,
            command_resend_ms: 2_000,
            robot_lost_grace_ms: 5_000,
            state_dir: None,
        }
    }
}

impl PolicySettings {
    /// The coordination these settings name.
    pub fn coordination(&self) -> Result<sarp_agent::Coordination, PolicyError> {
        self.coordination
            .parse()
            .map_err(|_| PolicyError::Coordination(self.coordination.clone()))
    }

    /// The first look these settings name.
    pub fn first_look(&self) -> Result<sarp_agent::FirstLook, PolicyError> {
        self.first_look
            .parse()
            .map_err(|_| PolicyError::FirstLook(self.first_look.clone()))
    }

    /// The turn order these settings name.
    pub fn turn_order(&self) -> Result<sarp_agent::TurnOrder, PolicyError> {
        self.turn_order
            .parse()
            .map_err(|_| PolicyError::TurnOrder(self.turn_order.clone()))
    }

    /// The method these settings select.
    pub fn method(&self) -> Result<Method, PolicyError> {
        match Method::parse(&self.method) {
            Some(Method::Sarp) if self.carry_bias => Ok(Method::SarpCarryBias),
            Some(Method::Corpp) | None => Err(PolicyError::Method(self.method.clone())),
            Some(m) => Ok(m),
        }
    }
}

/// What the policy plans with: the maps (floor plans and their waypoints) and the planner
/// (measured detector rates, policy cache).
#[derive(Debug, Clone)]
pub struct Maps {
    pub world: Arc<World>,
    pub planner: Arc<Planner>,
}

#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error(transparent)]
    Agent(#[from] sarp_agent::AgentError),
    #[error(transparent)]
    World(#[from] sarp_world::WorldError),
    #[error("unknown or unsupported method {0:?}: the policy service runs sarp, sarp_carry_bias, sarp_prior, uniform and predefined")]
    Method(String),
    #[error("unknown coordination {0:?}: expected sequential or none")]
    Coordination(String),
    #[error("unknown first_look {0:?}: expected use or skip")]
    FirstLook(String),
    #[error("unknown turn_order {0:?}: expected mass or task")]
    TurnOrder(String),
    #[error("task {task}: {source}")]
    Solver {
        task: String,
        #[source]
        source: crate::solve::SolveThreadError,
    },
}
