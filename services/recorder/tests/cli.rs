//! The recorder's command line: bad arguments fail fast with a message naming the problem,
//! never a panic (`sarp_testkit::cli`).

use sarp_testkit::cli::{fails, run};

const RECORDER: &str = env!("CARGO_BIN_EXE_recorder");

#[test]
fn missing_out_is_a_usage_error() {
    let r = run(RECORDER, &[]);
    assert_eq!(r.code, Some(2));
    assert!(r.stderr.contains("--out"), "{}", r.stderr);
}

#[test]
fn an_unwritable_output_path_is_named() {
    let err = fails(
        RECORDER,
        &[
            "--out",
            "/proc/definitely/not/here.mcap",
            "--no-multicast-scouting",
            "--listen",
            "tcp/127.0.0.1:0",
        ],
    );
    assert!(err.contains("/proc/definitely/not/here.mcap"), "{err}");
}

#[test]
fn a_bad_cfg_override_is_named() {
    let err = fails(RECORDER, &["--out", "/tmp/x.mcap", "--cfg", "nonsense"]);
    assert!(err.contains("--cfg \"nonsense\""), "{err}");
}
