//! The `sarp` command line on bad input: a clear error naming the file or value, exit status 1,
//! never a panic. (Also makes `cargo test --workspace` build the `sarp` binary that the
//! integration tests and CI's pgmpy check run.)

use std::process::Command;

fn sarp(args: &[&str]) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_sarp"))
        .args(args)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!err.contains("panicked"), "sarp {args:?} panicked: {err}");
    (out.status.code().unwrap_or(-1), err)
}

#[test]
fn missing_and_malformed_files_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let (code, err) = sarp(&["solve", "/nonexistent/model.pomdp"]);
    assert_eq!(code, 1);
    assert!(err.contains("/nonexistent/model.pomdp"), "{err}");

    let bad = dir.path().join("bad.pomdp");
    std::fs::write(&bad, "discount: 0.95\nvalues: reward\nstates: 2\nactions: 1\nobservations: 1\nT: 0 : 0 : 5 0.5\n").unwrap();
    let (code, err) = sarp(&["solve", bad.to_str().unwrap()]);
    assert_eq!(code, 1);
    assert!(err.contains("line"), "a parse error names the line: {err}");

    let uai = dir.path().join("bad.uai");
    std::fs::write(&uai, "MARKOV\n2\n2 2\n1\n2 0 7\n").unwrap();
    let (code, err) = sarp(&["bp", uai.to_str().unwrap()]);
    assert_eq!(code, 1);
    assert!(err.contains("line"), "{err}");

    let mcap = dir.path().join("garbage.mcap");
    std::fs::write(&mcap, b"not an mcap file at all").unwrap();
    let (code, err) = sarp(&["mcap", "info", mcap.to_str().unwrap()]);
    assert_eq!(code, 1);
    assert!(err.contains("garbage.mcap"), "{err}");
}

#[test]
fn usage_errors_exit_2() {
    let (code, _) = sarp(&["no-such-command"]);
    assert_eq!(code, 2);
    let (code, err) = sarp(&["pomdp", "export", "--tpr", "0.9"]);
    assert_eq!(code, 2, "{err}");
}
