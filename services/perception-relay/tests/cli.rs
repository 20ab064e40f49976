//! The relay's command line: a bad service config, Zenoh flag or data directory is named in a
//! clear error, never a panic (`sarp_testkit::cli`). Also makes `cargo test --workspace` build
//! the binary that the process tests and `sarp launch` run.

const RELAY: &str = env!("CARGO_BIN_EXE_perception-relay");

#[test]
fn bad_arguments_are_named() {
    sarp_testkit::cli::bad_service_arguments_are_named(RELAY);
}

#[test]
fn a_missing_data_dir_is_named() {
    let err = sarp_testkit::cli::fails(
        RELAY,
        &[
            "--data-dir",
            "/nonexistent/sarp-data",
            "--no-multicast-scouting",
        ],
    );
    assert!(err.contains("/nonexistent/sarp-data"), "{err}");
}
