//! The base station's access control, end to end: `sarp router` runs
//! `deployments/base-station/router.json5` (usrpwd credentials + ACL) as its own process, and
//! in-process clients log in with the committed client configs as `services`, `r1` and `r2`.
//! Robot r1's own traffic flows both ways; everything it may not do (write under r2's prefix,
//! into the global graph or a task, forge its own commands, read r2's commands, query what is
//! not the graph) never arrives; a client with a wrong password or none never links.
//!
//! Each "nothing arrives" check sends the denied messages first, then a message that is
//! allowed on the same link, waits for that one and then one more second: had the router let
//! a denied message through, it would have been delivered before the control message.

use sarp_bus::{free_port, loopback_endpoint, Bus, ZenohArgs};
use sarp_tests::{bin, repo_root, ChildGuard};
use std::future::IntoFuture;
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;
use tokio::time::{timeout, Instant};
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::sample::{Sample, SampleKind};
use zenoh::Session;

/// The bound on a single Zenoh call.
const STEP: Duration = Duration::from_secs(10);
/// How long a positive check may take (declarations propagating through the router).
const ARRIVE: Duration = Duration::from_secs(15);
/// How long to keep listening after the control message for a denied one.
const SETTLE: Duration = Duration::from_secs(1);

type Sub = Subscriber<FifoChannelHandler<Sample>>;

async fn step<F: IntoFuture>(what: &str, f: F) -> F::Output {
    timeout(STEP, f.into_future())
        .await
        .unwrap_or_else(|_| panic!("{what}: no answer within {STEP:?}"))
}

/// The configs wait for the router without end (`connect/timeout_ms: -1`), and `zenoh::open`
/// blocks its thread while it retries, out of reach of a tokio timeout: bound the attempts here.
fn bounded_connect(limit: Duration) -> Vec<String> {
    vec![format!("connect/timeout_ms:{}", limit.as_millis())]
}

fn client_args(config: &Path, endpoint: &str, cfg: Vec<String>) -> ZenohArgs {
    ZenohArgs {
        config: Some(config.to_path_buf()),
        connect: vec![endpoint.to_owned()],
        cfg,
        fleet: "demo".into(),
        ..Default::default()
    }
}

/// Opens a client that must log in.
async fn login(config: &str, endpoint: &str, name: &str) -> Bus {
    let bus = step(
        name,
        Bus::open(
            &client_args(&repo_root().join(config), endpoint, bounded_connect(STEP)),
            name,
        ),
    )
    .await
    .unwrap_or_else(|e| panic!("{name}: {e}"));
    assert!(
        bus.wait_for_link(ARRIVE).await,
        "{name} did not link to the router with {config}"
    );
    bus
}

async fn put(session: &Session, key: &str, payload: &str) {
    step(&format!("put on {key}"), session.put(key, payload))
        .await
        .unwrap_or_else(|e| panic!("put on {key}: {e}"));
}

async fn subscribe(session: &Session, key: &str) -> Sub {
    step(
        &format!("subscribing to {key}"),
        session.declare_subscriber(key.to_owned()),
    )
    .await
    .unwrap_or_else(|e| panic!("subscribing to {key}: {e}"))
}

fn text(sample: &Sample) -> (String, String) {
    (
        sample.key_expr().as_str().to_owned(),
        sample
            .payload()
            .try_to_string()
            .unwrap_or_default()
            .into_owned(),
    )
}

/// Puts `payload` on `key` from `from` every 100 ms until `sub` receives it. Returns whether
/// it arrived within [`ARRIVE`] and everything `sub` received meanwhile.
async fn put_until_received(
    from: &Session,
    key: &str,
    payload: &str,
    sub: &Sub,
) -> (bool, Vec<(String, String)>) {
    let deadline = Instant::now() + ARRIVE;
    let mut seen = Vec::new();
    while Instant::now() < deadline {
        put(from, key, payload).await;
        let round = Instant::now() + Duration::from_millis(100);
        while let Ok(Ok(sample)) = tokio::time::timeout_at(round, sub.recv_async()).await {
            let got = text(&sample);
            let hit = got.0 == key && got.1 == payload;
            seen.push(got);
            if hit {
                return (true, seen);
            }
        }
    }
    (false, seen)
}

/// Everything `sub` receives during `window`.
async fn drain(sub: &Sub, window: Duration) -> Vec<(String, String)> {
    let end = Instant::now() + window;
    let mut seen = Vec::new();
    while let Ok(Ok(sample)) = tokio::time::timeout_at(end, sub.recv_async()).await {
        seen.push(text(&sample));
    }
    seen
}

/// The payloads of every reply to a `get` on `selector` within `window`.
async fn get(session: &Session, selector: &str, window: Duration) -> Vec<String> {
    let replies = step(
        &format!("get {selector}"),
        session.get(selector.to_owned()).timeout(window),
    )
    .await
    .unwrap_or_else(|e| panic!("get {selector}: {e}"));
    let mut out = Vec::new();
    let end = Instant::now() + window + Duration::from_secs(1);
    while let Ok(Ok(reply)) = tokio::time::timeout_at(end, replies.recv_async()).await {
        if let Ok(sample) = reply.result() {
            out.push(text(sample).1);
        }
    }
    out
}

/// Answers every query on `key` with `payload` until the returned task is aborted; the counter
/// says how many queries reached the queryable.
async fn serve(
    session: &Session,
    key: &str,
    payload: &'static str,
) -> (tokio::task::JoinHandle<()>, Arc<AtomicUsize>) {
    let queryable = step(
        &format!("queryable {key}"),
        session.declare_queryable(key.to_owned()),
    )
    .await
    .unwrap_or_else(|e| panic!("queryable {key}: {e}"));
    let key = key.to_owned();
    let count = Arc::new(AtomicUsize::new(0));
    let counted = count.clone();
    let task = tokio::spawn(async move {
        while let Ok(query) = queryable.recv_async().await {
            counted.fetch_add(1, Ordering::SeqCst);
            let _ = timeout(STEP, query.reply(key.clone(), payload)).await;
        }
    });
    (task, count)
}

/// Starts the router from the repo root (its config names the credentials file relative to
/// the current directory) and waits for its `up` line.
/// The router of `deployments/base-station/router.json5` on `endpoint`: `sarp router`, or
/// zenohd when `SARP_ZENOHD` names a zenohd 1.10.2 binary (the same config must work with
/// both; zenohd prints no ready line, so its port is polled).
fn start_router(endpoint: &str) -> ChildGuard {
    if let Some(zenohd) = std::env::var_os("SARP_ZENOHD") {
        let router = ChildGuard::spawn(
            "zenohd",
            Command::new(zenohd)
                .current_dir(repo_root())
                .args([
                    "-c",
                    "deployments/base-station/router.json5",
                    "-l",
                    endpoint,
                ])
                .stdout(Stdio::null())
                .stderr(Stdio::null()),
        );
        let addr = endpoint.trim_start_matches("tcp/");
        let deadline = std::time::Instant::now() + Duration::from_secs(30);
        while std::net::TcpStream::connect(addr).is_err() {
            assert!(
                std::time::Instant::now() < deadline,
                "zenohd did not listen on {addr} within 30 s"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
        return router;
    }
    let mut router = ChildGuard::spawn(
        "sarp router",
        Command::new(bin("sarp", "sarp"))
            .current_dir(repo_root())
            .args([
                "router",
                "--config",
                "deployments/base-station/router.json5",
                "--listen",
                endpoint,
            ])
            .stdout(Stdio::piped())
            .stderr(Stdio::null()),
    );
    let stdout = router
        .child
        .as_mut()
        .and_then(|c| c.stdout.take())
        .expect("the router's stdout is piped");
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let deadline = std::time::Instant::now() + Duration::from_secs(30);
    loop {
        let left = deadline.saturating_duration_since(std::time::Instant::now());
        match rx.recv_timeout(left) {
            Ok(line) if line.starts_with("router ") && line.ends_with(" up") => return router,
            Ok(_) => {}
            Err(e) => panic!("the router printed no `up` line within 30 s ({e})"),
        }
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn robots_are_confined_to_their_own_keys() {
    let endpoint = loopback_endpoint(free_port().unwrap());
    let _router = start_router(&endpoint);

    let services = login(
        "deployments/base-station/clients/services.json5",
        &endpoint,
        "services",
    )
    .await;
    let r1 = login("deployments/robots/r1.json5", &endpoint, "robot-r1").await;
    let r2 = login("deployments/robots/r2.json5", &endpoint, "robot-r2").await;
    let (svc, s1, s2) = (services.session(), r1.session(), r2.session());
    let everything = subscribe(svc, "sarp/demo/**").await;
    let alive = step(
        "liveliness subscriber",
        svc.liveliness()
            .declare_subscriber("sarp/demo/**/alive")
            .history(true),
    )
    .await
    .unwrap();

    // --- r1 writes under its own prefix: the services see it ---
    let (ok, mut seen) =
        put_until_received(s1, "sarp/demo/robot/r1/observation", "r1-obs", &everything).await;
    assert!(ok, "r1's observation never reached the services");
    // A declared publisher (writer-side filtering) needs the subscriptions to be announced to
    // the robot: it only sends once it has seen the services' subscriber.
    let publisher = step(
        "publisher",
        s1.declare_publisher("sarp/demo/robot/r1/perception/raw"),
    )
    .await
    .unwrap();
    let deadline = Instant::now() + ARRIVE;
    while !step("matching", publisher.matching_status())
        .await
        .is_ok_and(|m| m.matching())
    {
        assert!(
            Instant::now() < deadline,
            "r1's publisher never saw the services' subscription"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    step("publisher put", publisher.put("r1-raw"))
        .await
        .unwrap();
    seen.extend(drain(&everything, SETTLE).await);
    assert!(
        seen.contains(&("sarp/demo/robot/r1/perception/raw".into(), "r1-raw".into())),
        "r1's declared publisher sent nothing the services received: {seen:?}"
    );

    // --- r1 writes anywhere else: denied ---
    let denied = [
        "sarp/demo/robot/r2/observation",
        "sarp/demo/robot/r2/perception/raw",
        "sarp/demo/robot/r1/command",
        "sarp/demo/graph/delta",
        "sarp/demo/graph/local/r1",
        "sarp/demo/tasks",
        "sarp/demo/status/policy/0",
    ];
    for key in denied {
        put(s1, key, "r1-denied").await;
    }
    let (ok, mut seen) =
        put_until_received(s1, "sarp/demo/robot/r1/status", "r1-control", &everything).await;
    assert!(ok, "r1's status (the control message) never arrived");
    seen.extend(drain(&everything, SETTLE).await);
    let leaked: Vec<_> = seen.iter().filter(|(_, p)| p == "r1-denied").collect();
    assert!(leaked.is_empty(), "r1 wrote where it may not: {leaked:?}");

    // --- liveliness: r1's own token is seen, tokens in others' names are not ---
    let mut tokens = Vec::new();
    for key in [
        "sarp/demo/robot/r2/alive",
        "sarp/demo/service/policy/0/alive",
        "sarp/demo/robot/r1/alive",
    ] {
        tokens.push(step(key, s1.liveliness().declare_token(key)).await.unwrap());
    }
    let deadline = Instant::now() + ARRIVE;
    let mut alive_keys = Vec::new();
    while !alive_keys.iter().any(|k| k == "sarp/demo/robot/r1/alive") {
        let left = deadline.saturating_duration_since(Instant::now());
        match timeout(left, alive.recv_async()).await {
            Ok(Ok(s)) if s.kind() == SampleKind::Put => {
                alive_keys.push(s.key_expr().as_str().to_owned())
            }
            Ok(Ok(_)) => {}
            _ => panic!("r1's liveliness token never reached the services: {alive_keys:?}"),
        }
    }
    let settle = Instant::now() + SETTLE;
    while let Ok(Ok(s)) = tokio::time::timeout_at(settle, alive.recv_async()).await {
        alive_keys.push(s.key_expr().as_str().to_owned());
    }
    alive_keys.sort();
    alive_keys.dedup();
    assert_eq!(
        alive_keys,
        ["sarp/demo/robot/r1/alive"],
        "liveliness tokens the services saw"
    );
    let mut listed = Vec::new();
    let replies = step(
        "liveliness get",
        svc.liveliness()
            .get("sarp/demo/**/alive")
            .timeout(Duration::from_secs(2)),
    )
    .await
    .unwrap();
    while let Ok(Ok(reply)) = timeout(Duration::from_secs(3), replies.recv_async()).await {
        if let Ok(s) = reply.result() {
            listed.push(s.key_expr().as_str().to_owned());
        }
    }
    listed.sort();
    listed.dedup();
    assert_eq!(listed, ["sarp/demo/robot/r1/alive"], "liveliness query");

    // --- r1 reads its commands, the task events and the graph ---
    let commands = subscribe(s1, "sarp/demo/robot/r1/command").await;
    let tasks = subscribe(s1, "sarp/demo/tasks").await;
    let deltas = subscribe(s1, "sarp/demo/graph/delta").await;
    for (key, sub) in [
        ("sarp/demo/robot/r1/command", &commands),
        ("sarp/demo/tasks", &tasks),
        ("sarp/demo/graph/delta", &deltas),
    ] {
        let (ok, _) = put_until_received(svc, key, "svc-msg", sub).await;
        assert!(ok, "r1 never received the services' {key}");
    }
    let (summary_task, summary_queries) = serve(svc, "sarp/demo/fleet/summary", "summary").await;
    let (graph_task, _) = serve(svc, "sarp/demo/graph/snapshot", "snapshot").await;
    let deadline = Instant::now() + ARRIVE;
    loop {
        let replies = get(s1, "sarp/demo/graph/snapshot", Duration::from_millis(500)).await;
        if replies == ["snapshot"] {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "r1's graph snapshot query got {replies:?}"
        );
    }
    // The summary queryable was declared before the snapshot one, so it is known by now.
    let replies = get(s1, "sarp/demo/fleet/summary", SETTLE).await;
    assert!(
        replies.is_empty(),
        "r1 queried the fleet summary: {replies:?}"
    );
    assert_eq!(
        summary_queries.load(Ordering::SeqCst),
        0,
        "r1's query on the fleet summary reached the services"
    );
    summary_task.abort();
    graph_task.abort();

    // --- r1 reads nothing of r2's: its commands and observations stay away from r1 ---
    let r2_commands = subscribe(s1, "sarp/demo/robot/r2/command").await;
    let all_observations = subscribe(s1, "sarp/demo/robot/*/observation").await;
    let own_r2 = subscribe(s2, "sarp/demo/robot/r2/command").await;
    let (ok, _) = put_until_received(svc, "sarp/demo/robot/r2/command", "svc-r2", &own_r2).await;
    assert!(ok, "r2 never received its own command");
    let (ok, _) =
        put_until_received(s2, "sarp/demo/robot/r2/observation", "r2-obs", &everything).await;
    assert!(ok, "r2's observation never reached the services");
    let (ok, _) = put_until_received(svc, "sarp/demo/robot/r1/command", "svc-ctl", &commands).await;
    assert!(ok, "r1 never received the control command");
    let mut got = drain(&r2_commands, SETTLE).await;
    got.extend(drain(&all_observations, Duration::ZERO).await);
    let foreign: Vec<_> = got
        .iter()
        .filter(|(_, p)| p.starts_with("svc-") || p.starts_with("r2-"))
        .collect();
    assert!(foreign.is_empty(), "r1 read r2's traffic: {foreign:?}");

    // --- clients that cannot log in never link ---
    let wrong_password = {
        let mut cfg = bounded_connect(Duration::from_secs(2));
        cfg.push("transport/auth/usrpwd/password:\"not-the-password\"".to_owned());
        cfg
    };
    let intruders = [
        (
            "deployments/base-station/clients/services.json5",
            wrong_password,
        ),
        (
            "deployments/local/client.json5",
            bounded_connect(Duration::from_secs(2)),
        ),
    ];
    for (config, cfg) in intruders {
        let args = client_args(&repo_root().join(config), &endpoint, cfg);
        match timeout(STEP, Bus::open(&args, "intruder")).await {
            Err(_) => panic!("opening a client with {config} and {args:?} did not end"),
            // Refused: the usrpwd handshake fails on every attempt.
            Ok(Err(_)) => {}
            Ok(Ok(bus)) => {
                assert!(
                    !bus.wait_for_link(Duration::from_secs(2)).await,
                    "a client with {config} and {args:?} linked"
                );
                put(bus.session(), "sarp/demo/robot/r1/observation", "intruder").await;
                bus.close().await;
            }
        }
    }
    let (ok, mut seen) =
        put_until_received(s1, "sarp/demo/robot/r1/status", "r1-control-2", &everything).await;
    assert!(ok, "the control message after the intruders never arrived");
    seen.extend(drain(&everything, SETTLE).await);
    assert!(
        !seen.iter().any(|(_, p)| p == "intruder"),
        "an intruder's put arrived"
    );

    // --- a service kind writes only its own outputs: the perception relay may publish local
    // graphs and its status, not robot commands, graph deltas or task events ---
    let relay = login(
        "deployments/base-station/clients/perception-relay.json5",
        &endpoint,
        "perception-relay",
    )
    .await;
    let sr = relay.session();
    for key in [
        "sarp/demo/robot/r1/command",
        "sarp/demo/graph/delta",
        "sarp/demo/tasks",
        "sarp/demo/status/policy/0",
    ] {
        put(sr, key, "relay-denied").await;
    }
    let (ok, mut seen) =
        put_until_received(sr, "sarp/demo/graph/local/r1", "relay-control", &everything).await;
    assert!(
        ok,
        "the relay's own output (the control message) never arrived"
    );
    seen.extend(drain(&everything, SETTLE).await);
    let leaked: Vec<_> = seen.iter().filter(|(_, p)| p == "relay-denied").collect();
    assert!(
        leaked.is_empty(),
        "the relay wrote where it may not: {leaked:?}"
    );
    // It reads the fleet: robots' raw perception reaches it.
    let raw = subscribe(sr, "sarp/demo/robot/*/perception/raw").await;
    let (ok, _) =
        put_until_received(s1, "sarp/demo/robot/r1/perception/raw", "to-relay", &raw).await;
    assert!(ok, "r1's raw perception never reached the relay");
    relay.close().await;

    drop(tokens);
    for bus in [r1, r2, services] {
        bus.close().await;
    }
}
