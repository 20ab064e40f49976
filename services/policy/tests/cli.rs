//! The policy command line: a bad service config or Zenoh flag is named in a clear error,
//! never a panic. (Also makes `cargo test --workspace` build the binary that the process
//! tests and `sarp launch` run.)

use std::process::Command;

fn run(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_policy"))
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
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("bad.json");
    std::fs::write(&cfg, "{\"no_such_setting\": 1}").unwrap();
    let (ok, err) = run(&[
        "--service-config",
        cfg.to_str().unwrap(),
        "--no-multicast-scouting",
    ]);
    assert!(!ok);
    assert!(
        err.contains("bad.json") && err.contains("no_such_setting"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    let (ok, err) = run(&["--cfg", "mode", "--no-multicast-scouting"]);
    assert!(!ok);
    assert!(err.contains("--cfg"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}
