//! The router deployment end to end, every component its own OS process: `sarp launch` starts
//! the router (with access control) and every service and both robots in client mode from
//! `deployments/demo.deploy.json5`; `sarp task` runs a 2-robot search to its end; the result
//! must be the embedded `sarp search` of the same seed, the recording must hold the whole
//! search; the fleet monitor's dashboard shows both robots, every service and the outcome in
//! headless Chromium; SIGTERM to the launcher stops everything, leaving no process behind.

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

/// The fleet monitor's dashboard after the task, loaded in headless Chromium (its scripts
/// run: the DOM is what a browser shows): both robots, every service and the task's outcome
/// are on the page, and its screenshot is saved as a test artifact (`target/tmp/dashboard.png`).
fn dashboard_in_a_browser(addr: &str, result: &serde_json::Value) {
    let Some(chromium) = sarp_tests::chromium() else {
        sarp_tests::skip_outside_ci("the dashboard in Chromium is skipped (SARP_SKIP_BROWSER=1)");
        return;
    };
    // One snapshot (`?once`: no live stream), so that the virtual time budget runs out once
    // the page's requests (the summary, the map) are answered and its scripts have run.
    let url = format!("http://{addr}/?once");
    let budget = "--virtual-time-budget=10000".to_owned();
    let dom = sarp_tests::chromium_run(&chromium, &url, &["--dump-dom".to_owned(), budget.clone()]);
    let row = |table: &str, key: &str| {
        let start = dom
            .find(&format!("<table id=\"{table}\""))
            .unwrap_or_else(|| panic!("no table {table} in {dom}"));
        let body = &dom[start..];
        let body = &body[..body.find("</table>").unwrap_or(body.len())];
        let at = body
            .find(&format!("<tr data-key=\"{key}\">"))
            .unwrap_or_else(|| panic!("no {key} in the {table} table: {body}"));
        let r = &body[at..];
        r[..r.find("</tr>").unwrap_or(r.len())].to_owned()
    };
    // The header says what the page shows: a snapshot, not a live stream still connecting.
    assert!(
        dom.contains("<span id=\"connection\" class=\"state\">snapshot at "),
        "the header of a ?once page: {dom}"
    );
    for robot in ["r1", "r2"] {
        let r = row("robots", robot);
        assert!(r.contains(&format!("<td>{robot}</td>")), "{r}");
    }
    for service in [
        "recorder/0",
        "perception-relay/0",
        "graph-fusion/0",
        "inference/0",
        "policy/0",
        "fleet-monitor/0",
    ] {
        let r = row("services", service);
        assert!(
            r.contains("<td class=\"yes\">yes</td>"),
            "{service} not alive: {r}"
        );
    }
    let task = dom
        .split("<tr data-key=\"")
        .skip(1)
        .find(|r| r.contains("class=\"outcome\""))
        .unwrap_or_else(|| panic!("no task row: {dom}"));
    let outcome = format!(
        "<td class=\"outcome\">reported at {}</td>",
        result["reported_location"]
    );
    assert!(task.contains(&outcome), "{outcome} not in {task}");
    assert!(
        task.contains(&format!("<td>{}</td>", result["steps"])),
        "rounds {} not in {task}",
        result["steps"]
    );
    // The map of the task's scene, with both robots on it and a circle per waypoint.
    for robot in ["r1", "r2"] {
        assert!(
            dom.contains(&format!("<g class=\"robot\" data-robot=\"{robot}\">")),
            "{robot} not on the map: {dom}"
        );
    }
    assert!(
        dom.contains("class=\"waypoint\" data-waypoint=\"0\""),
        "no waypoints: {dom}"
    );
    let shot = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("dashboard.png");
    let _ = std::fs::remove_file(&shot);
    sarp_tests::chromium_run(
        &chromium,
        &url,
        &[
            format!("--screenshot={}", shot.display()),
            // Tall enough for the whole page: tables and the map below them.
            "--window-size=1280,1500".to_owned(),
            budget,
        ],
    );
    let png = std::fs::read(&shot).unwrap_or_default();
    assert!(
        png.starts_with(b"\x89PNG"),
        "no screenshot at {}",
        shot.display()
    );
    eprintln!("dashboard screenshot: {}", shot.display());
}

#[test]
fn two_robot_search_through_the_router_with_every_service_a_process() {
    let sarp = bin("sarp", "sarp");
    sarp_tests::service_binaries();
    let port = sarp_bus::free_port().unwrap();
    let router = format!("tcp/127.0.0.1:{port}");
    let dir = tempfile::tempdir().unwrap();
    let recording = dir.path().join("demo.mcap");
    let logs = dir.path().join("logs");
    let dashboard = format!("127.0.0.1:{}", sarp_bus::free_port().unwrap());
    let sets = [
        format!("router={router}"),
        format!("router_listen={router}"),
        format!("recording={}", recording.display()),
        format!("dashboard={dashboard}"),
        "foxglove_ws=127.0.0.1:0".to_owned(),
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
    let reference = sarp_tests::embedded_search(&["--robots", "2", "--seed", "1"]);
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
    dashboard_in_a_browser(&dashboard, &result);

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
