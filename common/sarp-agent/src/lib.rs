//! The SARP agent: everything that decides what a robot does, and nothing else.
//!
//! Invariant: no I/O, no async, no clock; deterministic. The evaluation (simulated world,
//! in-process perception) and the policy service (world over Zenoh) drive the same [`Task`],
//! so a search decides the same way in both.
//!
//! * [`model`]: the target-search POMDP of a map and a target class from measured detector
//!   rates (the paper's "POMDP model"), solved offline into an alpha-vector policy.
//! * [`cache`]: the [`Planner`], which owns the measured rates and an LRU cache of solved
//!   policies per (map, target rates, start).
//! * [`belief`]: Algorithm 1's two beliefs `b` (Bayes, paper eq. 2) and `b'` (what the policy
//!   acts on).
//! * [`agent`]: the [`Agent`] trait and one implementation per method (SARP, uniform POMDP,
//!   CORPP's prior, the predefined tour).
//! * [`task`]: one search task: robots, their positions, the shared belief and the round step
//!   function with the step limit.
//! * [`plan`]: what a task plans with ([`Plan`]): one solved POMDP, or
//! * [`hierarchy`]: a building's hierarchical plan (a room-level choice, then the room's POMDP).
//! * [`route`]: the predefined baseline's shortest tour.

pub mod agent;
pub mod belief;
pub mod cache;
pub mod error;
pub mod hierarchy;
pub mod model;
pub mod plan;
pub mod route;
pub mod task;

pub use agent::{build_agent, context_prior_belief, Agent, AgentInputs, AgentSpec, Method};
pub use belief::Belief;
pub use cache::{Planner, PolicyCache, SolveStats, DEFAULT_POLICY_CACHE_CAP};
pub use error::AgentError;
pub use hierarchy::HierarchicalPlan;
pub use model::{
    solve_model, waypoint_graph, CostUnit, DetectorRates, ModelConfig, SolveBudget, Solved,
    RATE_QUANTUM_FPR, RATE_QUANTUM_TPR,
};
pub use plan::Plan;
pub use route::{predefined_route, travel_m};
pub use task::{
    after_a_miss, spread, step_limit, turn_worth, Coordination, Decision, EndReason, FirstLook,
    RobotObservation, StepOutcome, Task, TaskEnd, TurnOrder,
};
