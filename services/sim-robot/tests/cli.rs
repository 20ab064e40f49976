//! The sim-robot command line: bad arguments are named in a clear error, never a panic
//! (`sarp_testkit::cli`). Also makes `cargo test --workspace` build the binary that
//! `sarp launch` runs.

use sarp_testkit::cli::fails;

const ROBOT: &str = env!("CARGO_BIN_EXE_sim-robot");

#[test]
fn bad_arguments_are_named() {
    let err = fails(ROBOT, &["--placement", "1", "--seed", "2"]);
    assert!(
        err.contains("--placement") && err.contains("--seed"),
        "{err}"
    );
    let err = fails(
        ROBOT,
        &[
            "--data-dir",
            "/nonexistent/sarp-data",
            "--no-multicast-scouting",
        ],
    );
    assert!(err.contains("/nonexistent/sarp-data"), "{err}");
}
