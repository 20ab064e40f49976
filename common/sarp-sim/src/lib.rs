//! The simulated world of a SARP search, shared by the evaluation, `sim-robot` and
//! `sarp search`, so that nothing re-implements it.
//!
//! Invariant: no I/O, no async, no clock; everything random comes from a seed, keyed by *what*
//! is random, never by the order of draws ([`seed`]).
//!
//! * [`robot`]: the simulated robot: motion with `p_move`, the detector, its seed streams.
//! * [`trial`]: drawing a trial (placement, target, start) from a seed, and its ground truth.
//! * [`building`]: the same for a building (a placement per room, a target, a start).
//! * [`task`]: the task that `--seed S` draws for K robots ([`plan_task`], on a building
//!   [`plan_building_task`]).
//! * [`training`]: the detector rates and the dataset `D` from the training floor plans.
//! * [`fixtures`]: malformed perception inputs for fault injection.

pub mod building;
pub mod error;
pub mod fixtures;
pub mod robot;
pub mod seed;
pub mod task;
pub mod training;
pub mod trial;

pub use building::{
    building_world, plan_scene_task, sample_building_trial, scenes_seen, BuildingTrialSpec,
    BuildingWorld,
};
pub use error::SimError;
pub use fixtures::MALFORMED_INPUTS;
pub use robot::{Motion, Move, SimRobot};
pub use seed::{mix_seed, robot_seed};
pub use task::{plan_building_task, plan_task, team_starts, PlannedTask};
pub use training::{default_training, training_dataset, training_rates};
pub use trial::{sample_trial, trial_world, TrialDraw, TrialSpec, TrialWorld};
