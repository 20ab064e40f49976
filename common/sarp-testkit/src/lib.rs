//! Helpers for the tests of every package, as a dev-dependency: where the real data is
//! ([`data_dir`]), and the command-line checks of the service binaries ([`cli`]).
//!
//! Each binary package keeps an integration test of its own (`tests/cli.rs`, using
//! `env!("CARGO_BIN_EXE_<name>")`), so that `cargo test --workspace` builds the binary that the
//! process tests and `sarp launch` run; what those tests check is written once, here. No I/O
//! beyond running the given binary and a temporary file, no workspace crates: the `sarp-tests`
//! crate may use it too without a dependency cycle.

pub mod cli;

use std::path::PathBuf;

/// The data directory every test reads: `SARP_DATA_DIR` (when set and not empty), else
/// `../shared/data` beside the repository's root, wherever the test runs from. One rule for
/// all the tests, the same as the tools' default (`sarp_world::DataDir::resolve`).
pub fn data_dir() -> PathBuf {
    std::env::var_os("SARP_DATA_DIR")
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data"))
}
