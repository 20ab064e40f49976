//! The inference command line: a bad service config or Zenoh flag is named in a clear error,
//! never a panic (the checks every service shares, `sarp_testkit::cli`). Also makes
//! `cargo test --workspace` build the binary that the process tests and `sarp launch` run.

#[test]
fn bad_arguments_are_named() {
    sarp_testkit::cli::bad_service_arguments_are_named(env!("CARGO_BIN_EXE_inference"));
}
