//! Restarts everywhere, every component its own OS process under
//! `sarp launch`:
//!
//! - a process with `restart: "on-failure"` killed with SIGKILL is started again after its
//!   back-off (0.5 s, then doubling), its liveliness token comes back; one with the default
//!   `never` stays down and is reported; a clean exit (status 0) is not restarted;
//! - the router of `deployments/restart.deploy.json5` killed with SIGKILL mid-task is started
//!   again on the same endpoint, every client reconnects, and the task goes on to its report;
//! - of the two meshed routers of `deployments/meshed.deploy.json5`, each killed mid-task (and
//!   not restarted), the fleet keeps running on the other and the task ends;
//! - the policy killed with SIGKILL mid-task is restarted, replays the task's journal and the
//!   task goes on to its report;
//! - the policy killed with SIGKILL just before a task is assigned (so that no policy hears
//!   the assignment) is restarted, gets the assignment again when its token appears, and the
//!   task ends exactly as the undisturbed embedded search of the same seed does;
//! - graph fusion killed with SIGKILL mid-task is restarted, comes back at the version it had
//!   published with the same instances, and the task ends exactly as the undisturbed embedded
//!   search of the same seed does.
//!
//! The tests run one at a time (each brings up a whole deployment on a small machine).

use sarp_bus::{free_port, loopback_endpoint, Bus, ZenohArgs};
use sarp_tests::{repo_root, signal, unique_fleet, Launched};
use std::sync::mpsc::Receiver;
use std::time::{Duration, Instant};

static ONE_AT_A_TIME: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

/// The next launcher line that satisfies `ok` within `wait` (the lines before it go to `seen`).
fn line_where(
    lines: &Receiver<String>,
    seen: &mut Vec<String>,
    wait: Duration,
    what: &str,
    ok: impl Fn(&str) -> bool,
) -> String {
    let deadline = Instant::now() + wait;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let Ok(line) = lines.recv_timeout(left) else {
            panic!("no launcher line {what} within {wait:?}: {seen:#?}");
        };
        seen.push(line.clone());
        if ok(&line) {
            return line;
        }
    }
}

/// The pid in a `launch: started NAME (pid N)` line.
fn started_pid(line: &str) -> u32 {
    line.rsplit_once("(pid ")
        .and_then(|(_, p)| p.trim_end_matches(')').parse().ok())
        .unwrap_or_else(|| panic!("no pid in {line:?}"))
}

/// A client of the deployment's routers with the deployment's client config (it waits for a
/// router and retries its endpoints after losing one).
async fn client(fleet: &str, routers: &[String]) -> Bus {
    let args = ZenohArgs {
        config: Some(repo_root().join("deployments/local/client.json5")),
        connect: routers.to_vec(),
        fleet: fleet.to_owned(),
        ..Default::default()
    };
    tokio::time::timeout(Duration::from_secs(20), Bus::open(&args, "restart-test"))
        .await
        .expect("the test client opens in time")
        .expect("the test client opens")
}

async fn change(sub: &sarp_bus::LivelinessSubscriber, wait: Duration, what: &str) -> bool {
    tokio::time::timeout(wait, sub.recv())
        .await
        .unwrap_or_else(|_| panic!("no liveliness change of {what} within {wait:?}"))
        .expect("the liveliness subscriber is open")
        .alive
}

#[tokio::test(flavor = "multi_thread")]
async fn a_crashed_process_is_restarted_with_a_back_off_only_under_on_failure() {
    let _one = ONE_AT_A_TIME.lock().await;
    sarp_tests::service_binaries();
    let fleet = unique_fleet("relaunch");
    let router = loopback_endpoint(free_port().unwrap());
    let dir = tempfile::tempdir().unwrap();
    let client_args = |service: &str| {
        format!(
            r#"["{service}", "--config", "deployments/local/client.json5", "--connect", "{router}", "--fleet", "{fleet}"]"#
        )
    };
    let description = dir.path().join("relaunch.deploy.json5");
    std::fs::write(
        &description,
        format!(
            r#"{{
  monitor: ["--config", "deployments/local/client.json5", "--connect", "{router}", "--fleet", "{fleet}"],
  hosts: {{ base: [
    {{ name: "router", first: true,
       run: ["sarp", "router", "--config", "deployments/local/router.json5", "--listen", "{router}"] }},
    {{ name: "fleet-monitor", restart: "on-failure", ready: "sarp/{fleet}/service/fleet-monitor/0/alive",
       run: {} }},
    {{ name: "perception-relay", ready: "sarp/{fleet}/service/perception-relay/0/alive",
       run: {} }},
  ] }},
}}"#,
            client_args("fleet-monitor"),
            client_args("perception-relay"),
        ),
    )
    .unwrap();
    let Launched {
        mut launcher,
        lines,
        pids,
    } = sarp_tests::launch(
        description.to_str().unwrap(),
        &[],
        &dir.path().join("logs"),
        Duration::from_secs(60),
    );
    let hub = client(&fleet, std::slice::from_ref(&router)).await;
    let keys = hub.keys().clone();
    let monitor_key = keys.service_alive("fleet-monitor", "0");
    let relay_key = keys.service_alive("perception-relay", "0");
    let monitor = hub.subscribe_liveliness(&monitor_key, false).await.unwrap();
    let relay = hub.subscribe_liveliness(&relay_key, false).await.unwrap();
    sarp_tests::wait_for_tokens(&hub, &monitor_key, 1, Duration::from_secs(10)).await;
    sarp_tests::wait_for_tokens(&hub, &relay_key, 1, Duration::from_secs(10)).await;
    let mut seen = Vec::new();

    // SIGKILL to both: the on-failure one comes back after 0.5 s, the other stays down.
    signal(pids["fleet-monitor"], "KILL");
    signal(pids["perception-relay"], "KILL");
    let wait = Duration::from_secs(20);
    let line = line_where(&lines, &mut seen, wait, "on the restart", |l| {
        l.starts_with("launch: fleet-monitor exited")
    });
    assert_eq!(
        line,
        "launch: fleet-monitor exited (signal 9); restarting in 0.5 s (restart 1)"
    );
    let restarted = line_where(&lines, &mut seen, wait, "on the new start", |l| {
        l.starts_with("launch: started fleet-monitor ")
    });
    let second_pid = started_pid(&restarted);
    assert_ne!(second_pid, pids["fleet-monitor"]);
    assert!(
        seen.iter()
            .any(|l| l == "launch: perception-relay exited unexpectedly (signal 9)"),
        "{seen:#?}"
    );
    assert!(!change(&monitor, wait, "the killed monitor").await);
    assert!(
        change(&monitor, wait, "the restarted monitor").await,
        "its token is back"
    );
    assert!(!change(&relay, wait, "the killed relay").await);

    // Killed again soon after: the delay doubles.
    signal(second_pid, "KILL");
    let line = line_where(&lines, &mut seen, wait, "on the second restart", |l| {
        l.starts_with("launch: fleet-monitor exited")
    });
    assert_eq!(
        line,
        "launch: fleet-monitor exited (signal 9); restarting in 1.0 s (restart 2)"
    );
    let restarted = line_where(&lines, &mut seen, wait, "on the third start", |l| {
        l.starts_with("launch: started fleet-monitor ")
    });
    assert!(!change(&monitor, wait, "the killed monitor").await);
    assert!(change(&monitor, wait, "the restarted monitor").await);
    // The relay (restart: never) never came back.
    assert_eq!(hub.alive_count(&relay_key).await.unwrap(), 0);
    assert!(
        relay.try_recv().is_none(),
        "the relay's token stays away: {seen:#?}"
    );

    // A clean exit (SIGTERM: the service stops with status 0) is not restarted.
    signal(started_pid(&restarted), "TERM");
    let line = line_where(&lines, &mut seen, wait, "on the clean exit", |l| {
        l.starts_with("launch: fleet-monitor exited")
    });
    assert_eq!(
        line,
        "launch: fleet-monitor exited unexpectedly (exit code 0)"
    );
    assert!(!change(&monitor, wait, "the stopped monitor").await);
    std::thread::sleep(Duration::from_secs(1));
    let later: Vec<String> = lines.try_iter().collect();
    assert!(
        !later.iter().any(|l| l.contains("started fleet-monitor")),
        "{later:#?}"
    );
    hub.close().await;
    // Two processes exited for good: the launcher says so in its exit status.
    assert_eq!(launcher.terminate(Duration::from_secs(30)), Some(1));
}

/// Drives `spec` on `hub`, and kills `victim` with SIGKILL once the task's first command has
/// gone out (its robots on their way); returns the task's run.
async fn task_with_a_kill(
    hub: &Bus,
    spec: &sarp_wire::TaskSpec,
    victim: u32,
) -> sarp_system::TaskRun {
    let mut killed = false;
    let run = sarp_system::drive_task(
        hub,
        spec,
        Duration::from_secs(60),
        |row| {
            if !killed && row.step >= 1 {
                signal(victim, "KILL");
                killed = true;
            }
        },
        || None,
    )
    .await
    .expect("the task ends");
    assert!(killed, "the kill happened during the task");
    run
}

fn assert_went_on(run: &sarp_system::TaskRun, what: &str) {
    assert_eq!(run.outcome.reason, "reported", "{what}: {run:?}");
    assert!(run.lost.is_empty(), "{what}: no robot lost: {run:?}");
    assert!(
        run.outcome.steps >= 2,
        "{what}: rounds after the kill: {run:?}"
    );
    assert!(
        run.rows.iter().any(|r| r.step >= 2),
        "{what}: commands after the kill: {run:?}"
    );
}

/// The first status of `service` within 20 s whose extra figures satisfy `ok`.
async fn status_where(
    sub: &sarp_bus::TypedSubscriber<sarp_wire::Status>,
    what: &str,
    ok: impl Fn(&dyn Fn(&str) -> Option<f64>) -> bool,
) -> sarp_wire::Status {
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let m = tokio::time::timeout(left, sub.recv())
            .await
            .unwrap_or_else(|_| panic!("no status showed {what}"))
            .expect("the subscriber is open")
            .expect("a good status");
        let s = m.envelope.body;
        let extra = |name: &str| s.extra.iter().find(|(n, _)| n == name).map(|(_, v)| *v);
        if ok(&extra) {
            return s;
        }
    }
}

fn planned(task_id: &str) -> sarp_wire::TaskSpec {
    let setup = sarp_tests::system_setup();
    // The placement the deployments' robots stand in (`sim-robot --seed 1`).
    let mut spec = sarp_system::plan_task(&setup, "FloorPlan1", None, 2, 1)
        .expect("the task plans")
        .spec;
    spec.task_id = task_id.to_owned();
    spec
}

#[tokio::test(flavor = "multi_thread")]
async fn the_router_killed_mid_task_comes_back_and_every_client_goes_on() {
    let _one = ONE_AT_A_TIME.lock().await;
    sarp_tests::service_binaries();
    let spec = planned("router-restart");
    let (
        Launched {
            mut launcher,
            lines,
            pids,
        },
        router,
        _dir,
    ) = launch_restart(&[]);
    let hub = client("restart", std::slice::from_ref(&router)).await;
    let policy = hub
        .subscribe::<sarp_wire::Status>(&hub.keys().status("policy", "0"))
        .await
        .unwrap();
    let t0 = Instant::now();
    let run = task_with_a_kill(&hub, &spec, pids["router"]).await;
    eprintln!(
        "task with a router restart: {:.1} s, {} rounds, {} commands",
        t0.elapsed().as_secs_f64(),
        run.outcome.steps,
        run.rows.len()
    );
    assert_went_on(&run, "after the router restart");
    // The robots' observations of the round under way went while the router was down (a move
    // takes 0.3 s, the router's restart at least 0.5 s): the policy sent their commands again,
    // and the robots' tokens came back before they counted as lost.
    let s = status_where(&policy, "a command sent again", |x| {
        x("commands_resent").is_some_and(|n| n >= 1.0)
    })
    .await;
    eprintln!("policy after the router restart: {:?}", s.extra);
    let mut seen = Vec::new();
    let line = line_where(
        &lines,
        &mut seen,
        Duration::from_secs(5),
        "on the router",
        |l| l.starts_with("launch: router exited"),
    );
    assert_eq!(
        line,
        "launch: router exited (signal 9); restarting in 0.5 s (restart 1)"
    );
    hub.close().await;
    // The restarted router and every client stop cleanly: no failure to report.
    assert_eq!(
        launcher.terminate(Duration::from_secs(60)),
        Some(0),
        "{seen:#?}"
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn either_of_two_meshed_routers_killed_mid_task_the_fleet_keeps_running() {
    let _one = ONE_AT_A_TIME.lock().await;
    sarp_tests::service_binaries();
    // Each router in turn is killed and not restarted: the task must end through the other.
    for (victim, keep) in [
        ("router-a", "restart_a=never"),
        ("router-b", "restart_b=never"),
    ] {
        let router_a = loopback_endpoint(free_port().unwrap());
        let router_b = loopback_endpoint(free_port().unwrap());
        let logs = tempfile::tempdir().unwrap();
        let Launched {
            mut launcher,
            lines,
            pids,
        } = sarp_tests::launch(
            "deployments/meshed.deploy.json5",
            &[
                format!("router_a={router_a}"),
                format!("router_b={router_b}"),
                keep.to_owned(),
            ],
            logs.path(),
            Duration::from_secs(120),
        );
        let hub = client("meshed", &[router_a.clone(), router_b.clone()]).await;
        let policy = hub
            .subscribe::<sarp_wire::Status>(&hub.keys().status("policy", "0"))
            .await
            .unwrap();
        let t0 = Instant::now();
        let run = task_with_a_kill(&hub, &planned(&format!("meshed-{victim}")), pids[victim]).await;
        eprintln!(
            "{victim} killed: task in {:.1} s, {} rounds",
            t0.elapsed().as_secs_f64(),
            run.outcome.steps
        );
        assert_went_on(&run, &format!("with {victim} killed"));
        let mut seen = Vec::new();
        line_where(
            &lines,
            &mut seen,
            Duration::from_secs(5),
            "on the victim",
            |l| l.starts_with(&format!("launch: {victim} exited")),
        );
        assert_eq!(
            seen.last().map(String::as_str),
            Some(format!("launch: {victim} exited unexpectedly (signal 9)").as_str()),
            "not restarted"
        );
        // Every service still reports, through the router that is left.
        let s = status_where(&policy, "the policy's status after the task", |x| {
            x("tasks_ended") == Some(1.0)
        })
        .await;
        eprintln!("policy: {:?}", s.extra);
        sarp_tests::wait_for_tokens(
            &hub,
            "sarp/meshed/service/*/0/alive",
            5,
            Duration::from_secs(10),
        )
        .await;
        sarp_tests::wait_for_tokens(
            &hub,
            "sarp/meshed/robot/*/alive",
            2,
            Duration::from_secs(10),
        )
        .await;
        assert!(
            !lines
                .try_iter()
                .any(|l| l.contains(&format!("started {victim}"))),
            "{victim} stays down"
        );
        hub.close().await;
        // The victim's exit is reported in the launcher's exit status; the rest stop cleanly.
        assert_eq!(launcher.terminate(Duration::from_secs(60)), Some(1));
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn the_policy_killed_mid_task_picks_the_task_up_from_its_journal() {
    let _one = ONE_AT_A_TIME.lock().await;
    sarp_tests::service_binaries();
    let spec = planned("policy-restart");
    let (
        Launched {
            mut launcher,
            lines,
            pids,
        },
        router,
        dir,
    ) = launch_restart(&[]);
    let state = dir.path().join("state");
    let hub = client("restart", std::slice::from_ref(&router)).await;
    let statuses = hub
        .subscribe::<sarp_wire::Status>(&hub.keys().status("policy", "0"))
        .await
        .unwrap();
    let run = task_with_a_kill(&hub, &spec, pids["policy"]).await;
    assert_went_on(&run, "after the policy restart");
    let mut seen = Vec::new();
    line_where(
        &lines,
        &mut seen,
        Duration::from_secs(5),
        "on the policy",
        |l| l.starts_with("launch: policy exited (signal 9); restarting in 0.5 s"),
    );
    // The restarted policy says it resumed the task from its journal and replayed its rounds.
    let status = status_where(&statuses, "the resumed task's end", |x| {
        x("tasks_resumed") == Some(1.0) && x("tasks_ended") == Some(1.0)
    })
    .await;
    eprintln!("the restarted policy: {:?}", status.extra);
    let replayed = status
        .extra
        .iter()
        .find(|(n, _)| n == "rounds_replayed")
        .map(|(_, v)| *v);
    assert!(replayed.is_some_and(|r| r >= 1.0), "{status:?}");
    // The journal went with the task's end; the record of ended tasks holds that end, so that
    // a policy restarted later answers a repeated assignment with it.
    let left: Vec<_> = std::fs::read_dir(state.join("policy"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(left, [policy::journal::ENDED], "{left:?}");
    let ended = policy::journal::ended(&state.join("policy"), 10).unwrap();
    assert_eq!(ended.len(), 1, "{ended:?}");
    assert_eq!(ended[0].task_id, spec.task_id, "{ended:?}");
    hub.close().await;
    assert_eq!(
        launcher.terminate(Duration::from_secs(60)),
        Some(0),
        "{seen:#?}"
    );
}

/// `deployments/restart.deploy.json5` on a free port with its state in a new directory (kept
/// alive by the returned guard), and `sets` besides; returns the router's endpoint too.
fn launch_restart(sets: &[String]) -> (Launched, String, tempfile::TempDir) {
    let router = loopback_endpoint(free_port().unwrap());
    let dir = tempfile::tempdir().unwrap();
    let mut all = vec![
        format!("router={router}"),
        format!("state={}", dir.path().join("state").display()),
    ];
    all.extend(sets.iter().cloned());
    let launched = sarp_tests::launch(
        "deployments/restart.deploy.json5",
        &all,
        &dir.path().join("logs"),
        Duration::from_secs(120),
    );
    (launched, router, dir)
}

/// The task ended as `reference` (the undisturbed embedded search's JSON, the same seed) did: the same report after
/// the same rounds at the same cost.
fn assert_as_undisturbed(run: &sarp_system::TaskRun, reference: &serde_json::Value) {
    assert_eq!(
        run.outcome.reported_location.map(u64::from),
        reference["reported_location"].as_u64(),
        "{run:?} vs {reference}"
    );
    assert_eq!(
        u64::from(run.outcome.steps),
        reference["steps"].as_u64().unwrap(),
        "{run:?} vs {reference}"
    );
    let cost = reference["total_cost"].as_f64().unwrap();
    assert!(
        (run.outcome.total_cost - cost).abs() < 1e-9,
        "cost {} vs {cost}: {run:?}",
        run.outcome.total_cost
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn graph_fusion_killed_mid_task_comes_back_at_its_version_and_the_task_ends_as_undisturbed() {
    let _one = ONE_AT_A_TIME.lock().await;
    sarp_tests::service_binaries();
    let reference = sarp_tests::embedded_search(&["--robots", "2", "--seed", "1"]);
    let spec = planned("fusion-restart");
    // Moves long enough that the restarted fusion (0.5 s back-off, start, restore, link) is
    // back before the robots' next images: then no image is lost and the task is undisturbed.
    let (
        Launched {
            mut launcher,
            lines,
            pids,
        },
        router,
        _dir,
    ) = launch_restart(&["move_ms=6000".to_owned()]);
    let hub = client("restart", std::slice::from_ref(&router)).await;
    // Every delta in order, and the snapshot asked for as soon as the restarted fusion
    // announces itself (before the robots' next images can change it).
    let deltas = hub
        .subscribe::<sarp_wire::GraphDelta>(&hub.keys().graph_delta())
        .await
        .unwrap();
    let asker = client("restart", std::slice::from_ref(&router)).await;
    let watcher = tokio::spawn(async move {
        let mut before = Vec::new();
        loop {
            let d = tokio::time::timeout(Duration::from_secs(90), deltas.recv())
                .await
                .expect("graph fusion announced itself within 90 s")
                .expect("the delta subscriber is open")
                .expect("a good delta")
                .envelope
                .body;
            if d.is_announcement() {
                // The router may forward the new queryable to `asker` after the announcement
                // to `hub`: until then a query ends with no reply at once, so ask again.
                let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
                let snapshot = loop {
                    if let Some(s) = asker.query_snapshot(Duration::from_secs(3)).await.unwrap() {
                        break s;
                    }
                    assert!(
                        tokio::time::Instant::now() < deadline,
                        "the restarted fusion answers the snapshot query"
                    );
                    tokio::time::sleep(Duration::from_millis(50)).await;
                };
                asker.close().await;
                return (before, d, snapshot.body);
            }
            before.push(d);
        }
    });
    let run = task_with_a_kill(&hub, &spec, pids["graph-fusion"]).await;
    let (before, announced, snapshot) = watcher.await.unwrap();
    let mut seen = Vec::new();
    line_where(
        &lines,
        &mut seen,
        Duration::from_secs(5),
        "on graph fusion",
        |l| l.starts_with("launch: graph-fusion exited (signal 9); restarting in 0.5 s"),
    );

    // The version and the instances it had published before the kill.
    let last = before.iter().map(|d| d.version).max().unwrap_or(0);
    assert!(
        last > 0,
        "fusion published deltas before the kill: {before:?}"
    );
    assert_eq!(announced.version, last, "the announced version");
    let mut ids = std::collections::BTreeSet::new();
    for d in &before {
        ids.extend(d.instances.iter().map(|i| i.id));
        for r in &d.removed {
            ids.remove(r);
        }
    }
    assert_eq!(
        snapshot.version, last,
        "the snapshot right after the restart"
    );
    let restored: std::collections::BTreeSet<u64> =
        snapshot.instances.iter().map(|i| i.id).collect();
    assert_eq!(
        restored, ids,
        "the restored instances are the published ones"
    );

    // The task ends as the undisturbed search of the same seed does.
    assert_went_on(&run, "after the graph fusion restart");
    assert_as_undisturbed(&run, &reference);
    hub.close().await;
    assert_eq!(
        launcher.terminate(Duration::from_secs(60)),
        Some(0),
        "{seen:#?}"
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn a_task_assigned_while_the_policy_is_down_is_taken_up_by_the_restarted_policy() {
    let _one = ONE_AT_A_TIME.lock().await;
    sarp_tests::service_binaries();
    let reference = sarp_tests::embedded_search(&["--robots", "2", "--seed", "1"]);
    let spec = planned("assigned-while-down");
    let (
        Launched {
            mut launcher,
            lines,
            pids,
        },
        router,
        _dir,
    ) = launch_restart(&[]);
    let hub = client("restart", std::slice::from_ref(&router)).await;
    let statuses = hub
        .subscribe::<sarp_wire::Status>(&hub.keys().status("policy", "0"))
        .await
        .unwrap();
    // No policy runs when the assignment goes out: the launcher starts one 0.5 s later.
    signal(pids["policy"], "KILL");
    let run = sarp_system::drive_task(&hub, &spec, Duration::from_secs(60), |_| {}, || None)
        .await
        .expect("the task ends");
    let mut seen = Vec::new();
    line_where(
        &lines,
        &mut seen,
        Duration::from_secs(5),
        "on the policy",
        |l| l.starts_with("launch: policy exited (signal 9); restarting in 0.5 s"),
    );
    assert_eq!(run.outcome.reason, "reported", "{run:?}");
    assert!(run.lost.is_empty(), "no robot lost: {run:?}");
    assert_as_undisturbed(&run, &reference);
    // The restarted policy ran the task once.
    let status = status_where(&statuses, "the task's end", |x| {
        x("tasks_ended") == Some(1.0)
    })
    .await;
    eprintln!("the restarted policy: {:?}", status.extra);
    hub.close().await;
    assert_eq!(
        launcher.terminate(Duration::from_secs(60)),
        Some(0),
        "{seen:#?}"
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn an_assignment_of_an_ended_task_is_answered_with_its_end_again() {
    // What a driver that missed a task's end (it went while the router was down: puts are not
    // queued) does: it assigns the task again, and the policy says how it ended, once more;
    // the robots do not start it again.
    let _one = ONE_AT_A_TIME.lock().await;
    sarp_tests::service_binaries();
    let spec = planned("ended-then-assigned");
    let (Launched { mut launcher, .. }, router, _dir) = launch_restart(&[]);
    let hub = client("restart", std::slice::from_ref(&router)).await;
    let policy = hub
        .subscribe::<sarp_wire::Status>(&hub.keys().status("policy", "0"))
        .await
        .unwrap();
    let first = sarp_system::drive_task(&hub, &spec, Duration::from_secs(60), |_| {}, || None)
        .await
        .expect("the task ends");
    assert_eq!(first.outcome.reason, "reported", "{first:?}");
    let t0 = Instant::now();
    let again = sarp_system::drive_task(&hub, &spec, Duration::from_secs(20), |_| {}, || None)
        .await
        .expect("the repeated assignment is answered with the end");
    assert_eq!(again.outcome, first.outcome);
    assert!(again.rows.is_empty(), "nothing ran again: {again:?}");
    assert!(
        t0.elapsed() < sarp_system::TASK_QUIET,
        "answered at once, not after a re-send: {:?}",
        t0.elapsed()
    );
    let s = status_where(&policy, "the end sent again", |x| {
        x("ends_resent") == Some(1.0)
    })
    .await;
    assert_eq!(
        s.extra
            .iter()
            .find(|(n, _)| n == "tasks_ended")
            .map(|(_, v)| *v),
        Some(1.0),
        "{s:?}"
    );
    // The robots saw the end and left the assignment alone.
    for robot in ["r1", "r2"] {
        let sub = hub
            .subscribe::<sarp_wire::Status>(&hub.keys().robot_status(robot))
            .await
            .unwrap();
        status_where(&sub, "the repeated assignment ignored", |x| {
            x("assignments_of_ended_tasks") == Some(1.0)
        })
        .await;
    }
    // A command of the ended task that comes after its end (the two travel on different
    // keys) is counted, not rejected as a command of an unknown task.
    let sub = hub
        .subscribe::<sarp_wire::Status>(&hub.keys().robot_status("r1"))
        .await
        .unwrap();
    let before = status_where(&sub, "a status", |_| true).await;
    let late = sarp_wire::Command {
        task_id: spec.task_id.clone(),
        robot_id: "r1".into(),
        step: 99,
        action: sarp_wire::Action::Go(0),
        belief: vec![1.0],
        biased: false,
    };
    // The first put on a new publisher can go before Zenoh matches it with the robot's
    // subscriber: send it again, as the policy would, until the robot counts it.
    let mut after = None;
    for _ in 0..10 {
        hub.put(&hub.keys().command("r1"), late.clone())
            .await
            .unwrap();
        let deadline = Instant::now() + Duration::from_secs(2);
        while let Ok(Ok(Ok(m))) = tokio::time::timeout(
            deadline.saturating_duration_since(Instant::now()),
            sub.recv(),
        )
        .await
        {
            let s = m.envelope.body;
            if s.extra
                .iter()
                .any(|(n, v)| n == "commands_of_ended_tasks" && *v >= 1.0)
            {
                after = Some(s);
                break;
            }
        }
        if after.is_some() {
            break;
        }
    }
    let after = after.expect("the robot counted the late command");
    assert_eq!(after.rejected, before.rejected, "{after:?}");
    hub.close().await;
    assert_eq!(launcher.terminate(Duration::from_secs(60)), Some(0));
}
