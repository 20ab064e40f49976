//! Helpers for the tests of the service packages, as a dev-dependency.
//!
//! Each binary package keeps an integration test of its own (`tests/cli.rs`, using
//! `env!("CARGO_BIN_EXE_<name>")`), so that `cargo test --workspace` builds the binary that the
//! process tests and `sarp launch` run; what those tests check is written once, here. No I/O
//! beyond running the given binary and a temporary file, no workspace crates: the `sarp-tests`
//! crate may use it too without a dependency cycle.

pub mod cli;
