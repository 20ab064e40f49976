//! The Foxglove live view end to end: `sarp search --foxglove-ws 127.0.0.1:PORT` with two
//! robots, and an independent client (Python `websockets` + `jsonschema`,
//! `tests/scripts/foxglove_live_client.py`) connecting with the `foxglove.websocket.v1`
//! subprotocol, subscribing to `/robots` and `/graph` (and `/events`), and receiving messages
//! that parse and validate against the advertised (= committed Foxglove) schemas while the
//! search runs.

use sarp_tests::{bin, data_dir, repo_root, ChildGuard};
use std::path::PathBuf;
use std::process::{Command, Stdio};

/// `SARP_PYTHON` with `websockets` and `jsonschema` (`.ci/run` installs them from
/// `tests/scripts/requirements.txt`); in CI (`CI` set) their absence is a failure.
fn python_with_websockets() -> Option<PathBuf> {
    sarp_tests::python_with(&["websockets", "jsonschema"])
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free loopback port")
}

#[test]
fn a_python_foxglove_client_follows_a_running_search() {
    let Some(py) = python_with_websockets() else {
        sarp_tests::skip_outside_ci(
            "no Python with websockets and jsonschema (.ci/run makes one; set SARP_PYTHON)",
        );
        return;
    };
    let port = free_port();
    let url = format!("ws://127.0.0.1:{port}/");
    let log = tempfile::NamedTempFile::new().unwrap();
    let mut search = ChildGuard::spawn(
        "sarp search",
        Command::new(bin("sarp", "sarp"))
            .current_dir(repo_root())
            .env("SARP_DATA_DIR", data_dir())
            .args(["search", "--robots", "2", "--seed", "1", "--json"])
            .arg("--foxglove-ws")
            .arg(format!("127.0.0.1:{port}"))
            .stdout(Stdio::piped())
            .stderr(log.reopen().unwrap()),
    );
    // The client retries until the search listens, then reads until the search closes the
    // connection (its monitor stops after the task).
    let client = Command::new(py)
        .arg(repo_root().join("tests/scripts/foxglove_live_client.py"))
        .arg(&url)
        .arg(repo_root().join("common/sarp-mcap/src/foxglove/schemas"))
        .arg("180")
        .args(["/robots", "/graph"])
        .output()
        .expect("python runs");
    // `sarp search` gives up by itself after its --timeout-s (120 s).
    let out = search
        .child
        .take()
        .expect("running")
        .wait_with_output()
        .expect("sarp search ends");
    let log = std::fs::read_to_string(log.path()).unwrap_or_default();
    assert!(out.status.success(), "sarp search failed:\n{log}");
    assert!(
        client.status.success(),
        "the client failed: {}\nsarp search:\n{log}",
        String::from_utf8_lossy(&client.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let seen: serde_json::Value = serde_json::from_slice(&client.stdout).unwrap();
    assert_eq!(seen["server"], "sarp search");
    assert!(seen["statuses"].as_array().unwrap().is_empty(), "{seen}");
    let topics = &seen["topics"];
    for topic in ["/robots", "/graph", "/events"] {
        let n = topics[topic]["before_end"].as_u64().unwrap();
        assert!(n > 0, "{topic}: nothing before the task ended: {seen}");
    }
    // Both robots drawn, and every instance of the final graph.
    let robots: Vec<&str> = topics["/robots"]["entities"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|e| e.as_str())
        .collect();
    assert!(
        robots.contains(&"robot/r1") && robots.contains(&"robot/r2"),
        "{robots:?}"
    );
    let instances = topics["/graph"]["entities"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e.as_str().is_some_and(|e| e.starts_with("instance/")))
        .count() as u64;
    assert!(instances > 0, "{seen}");
    // The task's end came over the live view too, with the outcome the search printed.
    let events: Vec<&str> = seen["events"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|e| e.as_str())
        .collect();
    let at = match report["reported_location"].as_u64() {
        Some(l) => format!("reported waypoint {l},"),
        None => "nothing reported,".into(),
    };
    let rounds = format!("{} rounds", report["steps"]);
    assert!(
        events
            .iter()
            .any(|e| e.contains(" ended (") && e.contains(&at) && e.ends_with(&rounds)),
        "{events:?} / {report}"
    );
}
