//! The relay's command line: a data directory that does not exist is named in the error.

use std::process::Command;

#[test]
fn a_missing_data_dir_is_named() {
    let out = Command::new(env!("CARGO_BIN_EXE_perception-relay"))
        .args([
            "--data-dir",
            "/nonexistent/sarp-data",
            "--no-multicast-scouting",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/nonexistent/sarp-data"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}
