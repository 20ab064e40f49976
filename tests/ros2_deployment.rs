//! `deployments/ros2.deploy.json5` through the launcher: the router and every service a
//! process, two simulated ROS 2 robots that speak only ROS 2 (`sim-robot --ros2`) and the
//! `ros2-bridge` standing in for them. `sarp task` runs a 2-robot search through the router to
//! the end that `sarp search --ros2` embedded in one process reaches, and every process stops
//! cleanly on SIGTERM.

use sarp_tests::{bin, repo_root};
use std::process::Command;
use std::time::Duration;

#[test]
fn a_two_robot_ros2_search_through_the_router_stops_cleanly() {
    let sarp = bin("sarp", "sarp");
    sarp_tests::service_binaries();
    let port = sarp_bus::free_port().unwrap();
    let router = format!("tcp/127.0.0.1:{port}");
    let dir = tempfile::tempdir().unwrap();
    let logs = dir.path().join("logs");
    let sarp_tests::Launched {
        mut launcher,
        lines: rx,
        pids,
    } = sarp_tests::launch(
        "deployments/ros2.deploy.json5",
        &[format!("router={router}")],
        &logs,
        Duration::from_secs(120),
    );
    assert_eq!(pids.len(), 8, "{pids:?}");
    let task = Command::new(&sarp)
        .current_dir(repo_root())
        .env("SARP_DATA_DIR", sarp_tests::data_dir())
        .args(["task", "--config", "deployments/local/client.json5"])
        .args([
            "--connect",
            &router,
            "--fleet",
            "ros2",
            "--robots",
            "2",
            "--seed",
            "1",
        ])
        .args(["--json", "--timeout-s", "90"])
        .output()
        .unwrap();
    assert!(
        task.status.success(),
        "sarp task: {}",
        String::from_utf8_lossy(&task.stderr)
    );
    let result: serde_json::Value = serde_json::from_slice(&task.stdout).expect("JSON");
    let reference = sarp_tests::embedded_search(&["--ros2", "--robots", "2", "--seed", "1"]);
    for field in ["found", "reported_location", "steps"] {
        assert_eq!(
            result[field], reference[field],
            "{field}: deployment {result} vs embedded {reference}"
        );
    }
    assert_eq!(result["found"], true, "{result}");
    let code = launcher.terminate(Duration::from_secs(60));
    let rest: Vec<String> = rx.try_iter().collect();
    assert_eq!(
        code,
        Some(0),
        "launcher exit; output after start: {rest:#?}"
    );
    assert_eq!(
        rest.iter()
            .filter(|l| l.contains(" stopped (exit code 0)"))
            .count(),
        8,
        "every process exits 0 on SIGTERM: {rest:#?}"
    );
}
