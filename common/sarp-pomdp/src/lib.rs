//! Discrete POMDPs for SARP's planning half: the model, Cassandra's `.pomdp` format, the
//! target-search model builder, a SARSOP-like point-based solver, alpha-vector policies and
//! beliefs.
//!
//! # Design
//!
//! **Sparse layout** ([`model`], [`sparse`]). Benchmark and target-search models have thousands
//! of states but one to a few successors per `(s, a)`, so `T` is one CSR matrix per action
//! (rows `s`, columns `s'`) and `O` one per action (rows `s'`, columns `o`). `R(s, a)` is dense
//! (`|A| x |S|`, the size of one alpha vector per action); `s'`/`o`-dependent rewards in a file
//! are reduced by expectation on load. Beliefs are [`SparseVec`]s. [`Pomdp::new`] validates every
//! row to 1e-9 and says which table, action and state is off, and by how much.
//!
//! **File format** ([`cassandra`]). A single-pass byte tokenizer hands out slices of the input;
//! names resolve through an FNV hash map; nothing is allocated per token (RockSample_7_8, 18.9
//! MB, parses in about 0.25 s against SARSOP's 11.1 s). Rows within the format's customary
//! 1e-5 are renormalised, beyond it rejected; parse errors name line and column; hostile sizes
//! are capped.
//!
//! **Target search** ([`target_search`]). Paper Sec. IV (`docs/design.md` §2):
//! `S^E x S^R + terminal`, `go_j`/`report_j`, Detected/NotDetected/NotApplicable, plus the H-2 variant with `k` extra
//! objects (`N^(k+1) x N + 1` states, joint observations). [`target_search::TargetSearchModel`]
//! keeps the index layout so beliefs over `S^E` map to and from full beliefs.
//!
//! **Solver** ([`solver`]). SARSOP/HSVI2-like: blind-policy lower bound improved by point-based
//! backups (`M_ao = T_a diag(O_ao)` precomputed sparse per `(a, o)`); upper bound from QMDP then
//! the fast informed bound (both the FIB vectors and their corner values) tightened by sawtooth
//! interpolation over belief points; SARSOP-style trials (upper-bound actions, every other
//! trial the lower bound's; the observation of largest weighted excess uncertainty; L/U target
//! levels with the upper bound standing in for SARSOP's value prediction, and deeper sampling
//! by `kappa`), every belief of a trial backed up deepest first; a kept, hashed belief tree
//! with per-node cached bounds; pointwise-dominance pruning and rare witness pruning at the
//! backed-up beliefs that keeps the blind-policy vectors. The lower
//! bound can also be seeded with exactly evaluated finite-state controllers ([`controller`]);
//! the target-search model offers sweep controllers, without which blind policies leave search
//! problems with many waypoints far from a useful policy. What is
//! simplified relative to SARSOP: no learned value prediction, upper-bound points pruned
//! only by replacement at the same belief, no MOMDP
//! factoring. Deterministic with a backup budget ([`SolveOptions::max_backups`]).
//!
//! **Policies** ([`policy`]). `argmax_alpha alpha . b`, our versioned JSON format, and SARSOP's
//! `.policy` XML (APPL's `AlphaPlanePoolSet::writeToFile` layout) in both directions.
//!
//! **Beliefs** ([`belief`]). The exact Bayes update of the paper's eq. 2 (an error names an
//! impossible observation). Algorithm 1's `b` and `b'` are the agent's (`sarp_agent::belief`).
//!
//! **Simulation** ([`simulate`]). A seeded simulator for a policy's discounted return.

pub mod belief;
pub mod cassandra;
pub mod controller;
pub mod model;
pub mod policy;
pub mod simulate;
pub mod solver;
pub mod sparse;
pub mod target_search;

pub use model::{ModelError, Pomdp, PomdpParts, Table};
pub use policy::AlphaPolicy;
pub use solver::{solve, SolveOptions, SolveReport};
pub use sparse::{Csr, SparseVec};
