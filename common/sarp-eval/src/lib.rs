//! The paper's evaluation (Sec. V): SARP and its baselines searching held-out AI2-THOR
//! floor plans with simulated perception, Table I and the H-2 scalability experiment.
//!
//! * [`setup`]: what every trial shares (world, detector rates, dataset `D`, CORPP rules) and
//!   the cache of offline-solved policies.
//! * [`trial`]: one trial: the simulated world (`sarp_sim`) and in-process perception feeding
//!   the agent (`sarp_agent`: SARP, SARP with carried bias, CORPP, uniform POMDP, predefined
//!   tour) on identical seeded perception.
//! * [`map`]: the search locations agents run on (a floor plan's waypoints or H-2's sub-map).
//! * [`corpp`]: CORPP's hand-written rules from AI2-THOR's compatible-receptacle table.
//! * [`table1`] / [`h2`]: the two experiments, their printed, CSV and JSON outputs;
//!   [`plot`]: their SVG figures; [`stats`]: the summaries.
//! * [`export`]: the model of one (floor plan, target) for `sarp pomdp export`.
//!
//! Everything is deterministic given the seeds: trials run in parallel but each derives its
//! randomness from (seed, floor plan, trial index), and solves use a backup budget.

pub mod building;
pub mod corpp;
pub mod error;
pub mod export;
pub mod h2;
pub mod map;
pub mod oracle;
pub mod plot;
mod results_dir;
pub mod setup;
pub mod stats;
pub mod table1;
pub mod trial;

pub use error::EvalError;
pub use export::target_search_model_for;
pub use h2::{run_h2, H2Config, H2Result};
pub use setup::{CostUnit, Setup, SetupConfig, SolveBudget};
pub use table1::{run_table1, Table1Config, Table1Result};
pub use trial::{run_team_trial, run_team_trial_with, run_trial, Method, TrialOutcome, TrialSpec};
