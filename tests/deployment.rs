//! The router deployment end to end, every component its own OS process: `sarp launch` starts
//! the router (with access control) and every service and both robots in client mode from
//! `deployments/demo.deploy.json5`; `sarp task` runs a 2-robot search to its end; the result
//! must be the embedded `sarp search` of the same seed, the recording must hold the whole
//! search; SIGTERM to the launcher stops everything, leaving no process behind.

use sarp_mcap::Recording;
use sarp_tests::{bin, repo_root};
use std::process::Command;
use std::time::Duration;

fn json(out: &std::process::Output, what: &str) -> serde_json::Value {
    assert!(
        out.status.success(),
        "{what} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout.lines().last().unwrap_or_default();
    serde_json::from_str(line).unwrap_or_else(|e| panic!("{what}: {e}: {stdout}"))
}

#[test]
fn two_robot_search_through_the_router_with_every_service_a_process() {
    let sarp = bin("sarp", "sarp");
    // The launcher finds the other binaries next to `sarp`.
    for (package, name) in [
        ("recorder", "recorder"),
        ("perception-relay", "perception-relay"),
        ("graph-fusion", "graph-fusion"),
        ("inference", "inference"),
        ("policy", "policy"),
        ("fleet-monitor", "fleet-monitor"),
        ("sim-robot", "sim-robot"),
    ] {
        bin(package, name);
    }
    let port = sarp_bus::free_port().unwrap();
    let router = format!("tcp/127.0.0.1:{port}");
    let dir = tempfile::tempdir().unwrap();
    let recording = dir.path().join("demo.mcap");
    let logs = dir.path().join("logs");
    let sets = [
        format!("router={router}"),
        format!("router_listen={router}"),
        format!("recording={}", recording.display()),
    ];
    let sarp_tests::Launched {
        mut launcher,
        lines: rx,
        pids,
    } = sarp_tests::launch(
        "deployments/demo.deploy.json5",
        &sets,
        &logs,
        Duration::from_secs(120),
    );
    let pids: Vec<(String, u32)> = pids.into_iter().collect();
    assert_eq!(pids.len(), 9, "{pids:?}");

    // The search, assigned by an operator client with the services' credentials.
    let task = Command::new(&sarp)
        .current_dir(repo_root())
        .env("SARP_DATA_DIR", sarp_tests::data_dir())
        .args([
            "task",
            "--config",
            "deployments/base-station/clients/operator.json5",
        ])
        .args([
            "--connect",
            &router,
            "--fleet",
            "demo",
            "--robots",
            "2",
            "--seed",
            "1",
        ])
        .args(["--json", "--timeout-s", "60"])
        .output()
        .unwrap();
    let result = json(&task, "sarp task");
    // The same search embedded in one process.
    let embedded = Command::new(&sarp)
        .current_dir(repo_root())
        .env("SARP_DATA_DIR", sarp_tests::data_dir())
        .args(["search", "--robots", "2", "--seed", "1", "--json"])
        .output()
        .unwrap();
    let reference = json(&embedded, "sarp search");
    for field in [
        "found",
        "reported_location",
        "true_location",
        "steps",
        "total_cost",
    ] {
        assert_eq!(
            result[field], reference[field],
            "{field}: deployment {result} vs embedded {reference}"
        );
    }
    assert_eq!(result["reason"], "reported", "{result}");
    assert!(result["lost"].as_array().unwrap().is_empty(), "{result}");

    // Stop everything; the recorder finishes its file.
    let code = launcher.terminate(Duration::from_secs(60));
    let rest: Vec<String> = rx.try_iter().collect();
    assert_eq!(
        code,
        Some(0),
        "launcher exit; output after start: {rest:#?}"
    );
    for (name, pid) in &pids {
        assert!(
            !std::path::Path::new(&format!("/proc/{pid}")).exists()
                || std::fs::read_to_string(format!("/proc/{pid}/stat"))
                    .is_ok_and(|s| s.contains(") Z ")),
            "{name} (pid {pid}) is still running"
        );
    }
    assert_eq!(
        rest.iter()
            .filter(|l| l.contains(" stopped (exit code 0)"))
            .count(),
        9,
        "every process exits 0 on SIGTERM: {rest:#?}"
    );

    let rec = Recording::open(&recording).unwrap();
    assert!(rec.info.truncated.is_none(), "{:?}", rec.info.truncated);
    let count = |pattern: &str| rec.matching(pattern).count();
    let steps = result["steps"].as_u64().unwrap() as usize;
    let commands = result["commands"].as_u64().unwrap() as usize;
    assert_eq!(count("sarp/demo/robot/*/command"), commands);
    // Each robot: its first image plus one per go command.
    assert_eq!(
        count("sarp/demo/robot/*/observation"),
        count("sarp/demo/robot/*/perception/raw")
    );
    assert_eq!(
        count("sarp/demo/graph/local/*"),
        count("sarp/demo/robot/*/perception/raw")
    );
    assert_eq!(
        count("sarp/demo/graph/delta"),
        count("sarp/demo/graph/local/*")
    );
    assert!(count("sarp/demo/robot/r1/observation") >= steps.min(1));
    let events: Vec<serde_json::Value> = rec
        .matching("sarp/demo/tasks")
        .map(|m| m.to_json().unwrap())
        .collect();
    assert!(
        events.iter().any(|e| e["body"]
            .get("Ended")
            .is_some_and(|o| o["steps"] == result["steps"])),
        "{events:#?}"
    );
    // Every service kind (its own user, confined by the router to its own outputs) and every
    // robot got its status through.
    for who in [
        "status/recorder/0",
        "status/perception-relay/0",
        "status/graph-fusion/0",
        "status/inference/0",
        "status/policy/0",
        "status/fleet-monitor/0",
        "robot/r1/status",
        "robot/r2/status",
        "fleet/summary",
    ] {
        assert!(
            count(&format!("sarp/demo/{who}")) > 0,
            "nothing recorded on {who}"
        );
    }
    // Every robot and service came and went: a put and a delete of each liveliness token.
    for token in [
        "sarp/demo/robot/r1/alive",
        "sarp/demo/robot/r2/alive",
        "sarp/demo/service/policy/0/alive",
        "sarp/demo/service/graph-fusion/0/alive",
    ] {
        assert_eq!(
            count(&format!("@liveliness/{token}")),
            2,
            "{token}: put and delete"
        );
    }
}
