//! `sarp mcap foxglove` end to end: a committed recording converted by the command line, read
//! back by the independent Python `mcap` reader and validated against Foxglove's JSON schemas
//! with `jsonschema` (`tests/scripts/validate_foxglove.py`); and a malformed input refused.

use sarp_tests::{bin, data_dir, repo_root};
use std::process::Command;

/// Every topic of `sarp_mcap::foxglove::TOPICS`, with its schema name.
const TOPICS: [(&str, &str); 7] = [
    ("/map", "foxglove.SceneUpdate"),
    ("/graph", "foxglove.SceneUpdate"),
    ("/robots", "foxglove.SceneUpdate"),
    ("/tf", "foxglove.FrameTransform"),
    ("/belief", "foxglove.SceneUpdate"),
    ("/belief/plot", "sarp.BeliefPlot"),
    ("/events", "foxglove.Log"),
];

fn sarp_foxglove(input: &std::path::Path, output: &std::path::Path) -> std::process::Output {
    Command::new(bin("sarp", "sarp"))
        .current_dir(repo_root())
        .env("SARP_DATA_DIR", data_dir())
        .args(["mcap", "foxglove"])
        .arg(input)
        .arg(output)
        .args(["--json"])
        .output()
        .expect("sarp runs")
}

#[test]
fn the_topic_table_is_the_libraries() {
    let lib: Vec<(&str, &str)> = sarp_mcap::foxglove::TOPICS
        .iter()
        .map(|t| (t.topic, t.schema_name))
        .collect();
    assert_eq!(lib, TOPICS);
}

#[test]
fn a_converted_recording_validates_against_foxglove_schemas_in_python() {
    let dir = tempfile::tempdir().unwrap();
    let input = repo_root().join("recordings/search-2robots.mcap");
    let output = dir.path().join("search-2robots.foxglove.mcap");
    let run = sarp_foxglove(&input, &output);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
    let before = sarp_mcap::Recording::open(&input).unwrap();
    assert_eq!(report["copied"], before.info.messages);
    assert_eq!(report["converter"]["undecodable"], 0);

    let Some(py) = std::env::var_os("SARP_PYTHON") else {
        eprintln!(
            "SKIPPED the Python half: SARP_PYTHON is not set (.ci/run sets it, with the \
             packages of tests/scripts/requirements.txt)"
        );
        return;
    };
    let checked = Command::new(py)
        .arg(repo_root().join("tests/scripts/validate_foxglove.py"))
        .arg(&input)
        .arg(&output)
        .arg(repo_root().join("common/sarp-mcap/src/foxglove/schemas"))
        .output()
        .expect("python runs");
    assert!(
        checked.status.success(),
        "{}",
        String::from_utf8_lossy(&checked.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&checked.stdout).unwrap();
    assert_eq!(v["raw_compared"], before.info.messages);
    for (topic, schema) in TOPICS {
        assert_eq!(v["topics"][topic]["schema"], schema, "{topic}: {v}");
        let n = v["topics"][topic]["messages"].as_u64().unwrap_or(0);
        assert!(n > 0, "{topic}: no messages");
        assert_eq!(report["converter"]["output"][topic], n, "{topic}");
    }
    assert_eq!(
        v["topics"].as_object().unwrap().len(),
        TOPICS.len(),
        "no other topics: {v}"
    );
}

#[test]
fn a_malformed_recording_is_a_clear_error_and_leaves_no_output() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("bad.mcap");
    std::fs::write(&input, b"\x89MCAP0\r\nthis is not a record").unwrap();
    let output = dir.path().join("out.mcap");
    let run = sarp_foxglove(&input, &output);
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(
        err.contains("bad.mcap") && err.contains("not a readable MCAP file"),
        "{err}"
    );
    assert!(!output.exists(), "a failed conversion leaves no file");
}
