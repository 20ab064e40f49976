//! The recorder's command line: bad arguments fail fast with a message naming the problem.

use std::process::Command;

fn recorder() -> Command {
    Command::new(env!("CARGO_BIN_EXE_recorder"))
}

#[test]
fn missing_out_is_a_usage_error() {
    let out = recorder().output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--out"));
}

#[test]
fn an_unwritable_output_path_is_named() {
    let out = recorder()
        .args([
            "--out",
            "/proc/definitely/not/here.mcap",
            "--no-multicast-scouting",
        ])
        .args(["--listen", "tcp/127.0.0.1:0"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/proc/definitely/not/here.mcap"), "{err}");
}

#[test]
fn a_bad_cfg_override_is_named() {
    let out = recorder()
        .args(["--out", "/tmp/x.mcap", "--cfg", "nonsense"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--cfg \"nonsense\""));
}
