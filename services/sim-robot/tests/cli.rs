//! The sim-robot command line: bad arguments are named in a clear error, never a panic. (Also
//! makes `cargo test --workspace` build the binary that `sarp launch` runs.)

use std::process::Command;

fn run(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_sim-robot"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn bad_arguments_are_named() {
    let (ok, err) = run(&["--placement", "1", "--seed", "2"]);
    assert!(!ok);
    assert!(
        err.contains("--placement") && err.contains("--seed"),
        "{err}"
    );
    let (ok, err) = run(&[
        "--data-dir",
        "/nonexistent/sarp-data",
        "--no-multicast-scouting",
    ]);
    assert!(!ok);
    assert!(err.contains("/nonexistent/sarp-data"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}
