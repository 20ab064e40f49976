//! The base station's access control, end to end, in both of its deployments: `sarp router`
//! runs as its own process with `deployments/base-station/router.json5` (usrpwd credentials)
//! or `deployments/tls/router.json5` (mutual TLS, subjects by certificate common name, with
//! certificates made by `sarp certs make`), and in-process clients log in with the committed
//! client configs as `services`, `r1`, `r2` and `perception-relay`. The same checks run over
//! both: robot r1's own traffic flows both ways; everything it may not do (write under r2's
//! prefix, into the global graph or a task, forge its own commands, read r2's commands, query
//! what is not the graph) never arrives; a client that cannot prove who it is (a wrong password
//! or none; a certificate from another CA or none) never links.
//!
//! Each "nothing arrives" check sends the denied messages first, then a message that is
//! allowed on the same link, waits for that one and then one more second: had the router let
//! a denied message through, it would have been delivered before the control message.

use sarp_bus::{free_port, loopback_endpoint, Bus, ZenohArgs};
use sarp_tests::{bin, repo_root, ChildGuard};
use serde_json::Value;
use std::future::IntoFuture;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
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

/// How clients prove who they are to the router.
enum Auth {
    /// `deployments/base-station/`: usrpwd users.
    Usrpwd,
    /// `deployments/tls/`: certificates made by `sarp certs make` into
    /// `<root>/deployments/tls/certs` (the router runs in `root`, so the committed config's
    /// relative paths find them), and a second CA's in `<root>/foreign`.
    Tls { root: tempfile::TempDir },
}

/// A router of one of the two deployments, on its own port, and how to log in to it.
struct Deployment {
    auth: Auth,
    endpoint: String,
    _router: ChildGuard,
}

impl Deployment {
    fn usrpwd() -> Self {
        let endpoint = loopback_endpoint(free_port().unwrap());
        let router = start_router("deployments/base-station/router.json5", &endpoint, None);
        Self {
            auth: Auth::Usrpwd,
            endpoint,
            _router: router,
        }
    }

    fn tls() -> Self {
        let root = tempfile::tempdir().unwrap();
        let certs = root.path().join("deployments/tls/certs");
        certs_make(&certs, &[]);
        // An identity the fleet's CA signed but the router's subjects do not name.
        certs_make(&certs, &["--client", "r3"]);
        // Another CA, with a certificate in r1's name.
        certs_make(&root.path().join("foreign"), &["--client", "r1"]);
        let port = free_port().unwrap();
        let router = start_router(
            "deployments/tls/router.json5",
            &format!("tls/127.0.0.1:{port}"),
            Some(root.path()),
        );
        Self {
            auth: Auth::Tls { root },
            endpoint: format!("tls/127.0.0.1:{port}"),
            _router: router,
        }
    }

    /// Where `sarp certs make` put the fleet's certificates (`None` without TLS).
    fn certs(&self) -> Option<PathBuf> {
        match &self.auth {
            Auth::Usrpwd => None,
            Auth::Tls { root } => Some(root.path().join("deployments/tls/certs")),
        }
    }

    /// The committed client config of `identity` (`services`, `r1`, ...).
    fn config(&self, identity: &str) -> PathBuf {
        repo_root().join(match (&self.auth, identity) {
            (Auth::Usrpwd, r) if r.starts_with('r') => format!("deployments/robots/{r}.json5"),
            (Auth::Usrpwd, kind) => format!("deployments/base-station/clients/{kind}.json5"),
            (Auth::Tls { .. }, id) => format!("deployments/tls/clients/{id}.json5"),
        })
    }

    /// The arguments of a client with `identity`'s committed config; over TLS the certificate
    /// paths point into the test's directory, at `identity`'s own certificate.
    fn args(&self, identity: &str, cfg: Vec<String>) -> ZenohArgs {
        self.args_with_cert(identity, identity, cfg)
    }

    /// [`Deployment::args`] with `identity`'s config presenting `cert`'s certificate.
    fn args_with_cert(&self, identity: &str, cert: &str, mut cfg: Vec<String>) -> ZenohArgs {
        if let Some(certs) = self.certs() {
            cfg.extend(tls_paths(&certs.join("ca.pem"), Some((&certs, cert))));
        }
        client_args(&self.config(identity), &self.endpoint, cfg)
    }

    /// Opens a client that must log in as `identity`.
    async fn login(&self, identity: &str) -> Bus {
        let args = self.args(identity, bounded_connect(STEP));
        let bus = step(identity, Bus::open(&args, identity))
            .await
            .unwrap_or_else(|e| panic!("{identity}: {e}"));
        assert!(
            bus.wait_for_link(ARRIVE).await,
            "{identity} did not link to the router with {args:?}"
        );
        bus
    }

    /// Clients that cannot prove who they are, each with what is wrong with it.
    fn intruders(&self) -> Vec<(&'static str, ZenohArgs)> {
        let quick = || bounded_connect(Duration::from_secs(2));
        match &self.auth {
            Auth::Usrpwd => {
                let mut wrong = quick();
                wrong.push("transport/auth/usrpwd/password:\"not-the-password\"".to_owned());
                vec![
                    ("a wrong password", self.args("services", wrong)),
                    (
                        "no credentials",
                        client_args(
                            &repo_root().join("deployments/local/client.json5"),
                            &self.endpoint,
                            quick(),
                        ),
                    ),
                ]
            }
            Auth::Tls { root } => {
                let certs = root.path().join("deployments/tls/certs");
                let foreign = root.path().join("foreign");
                let mut other_ca = quick();
                other_ca.extend(tls_paths(&certs.join("ca.pem"), Some((&foreign, "r1"))));
                let mut no_cert = quick();
                no_cert.extend(tls_paths(&certs.join("ca.pem"), None));
                let r1 = self.config("r1");
                vec![
                    (
                        "r1's name in a certificate from another CA",
                        client_args(&r1, &self.endpoint, other_ca),
                    ),
                    (
                        "no client certificate",
                        client_args(&r1, &self.endpoint, no_cert),
                    ),
                ]
            }
        }
    }
}

/// `--cfg` overrides naming the CA to trust and the client's certificate (`Some((dir, name))`:
/// `dir/name.pem` and `dir/name.key`; `None`: present none, mutual TLS off on this side).
fn tls_paths(ca: &Path, client: Option<(&Path, &str)>) -> Vec<String> {
    let key = |k: &str, v: &Path| format!("transport/link/tls/{k}:{:?}", v.display().to_string());
    let mut cfg = vec![key("root_ca_certificate", ca)];
    match client {
        Some((dir, name)) => {
            cfg.push(key("connect_certificate", &dir.join(format!("{name}.pem"))));
            cfg.push(key("connect_private_key", &dir.join(format!("{name}.key"))));
        }
        None => {
            cfg.push("transport/link/tls/enable_mtls:false".to_owned());
            cfg.push("transport/link/tls/connect_certificate:null".to_owned());
            cfg.push("transport/link/tls/connect_private_key:null".to_owned());
        }
    }
    cfg
}

/// `sarp certs make --out dir ARGS`, as a user runs it.
fn certs_make(dir: &Path, args: &[&str]) {
    let out = Command::new(bin("sarp", "sarp"))
        .args(["certs", "make", "--out"])
        .arg(dir)
        .args(args)
        .output()
        .expect("sarp certs make runs");
    assert!(
        out.status.success(),
        "sarp certs make --out {} {args:?}: {}",
        dir.display(),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The router of `config` (relative to the repo root) on `endpoint`, in `cwd` (default: the
/// repo root, where the configs' relative paths point): `sarp router`, or zenohd when
/// `SARP_ZENOHD` names a zenohd 1.10.2 binary (the same config must work with both; zenohd
/// prints no ready line, so its port is polled).
fn start_router(config: &str, endpoint: &str, cwd: Option<&Path>) -> ChildGuard {
    let config = repo_root().join(config);
    let cwd = cwd.map_or_else(repo_root, Path::to_path_buf);
    if let Some(zenohd) = std::env::var_os("SARP_ZENOHD") {
        let router = ChildGuard::spawn(
            "zenohd",
            Command::new(zenohd)
                .current_dir(&cwd)
                .arg("-c")
                .arg(&config)
                .args(["-l", endpoint])
                .stdout(Stdio::null())
                .stderr(Stdio::null()),
        );
        let addr = endpoint.split_once('/').map_or(endpoint, |(_, a)| a);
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
            .current_dir(&cwd)
            .arg("router")
            .arg("--config")
            .arg(&config)
            .args(["--listen", endpoint])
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
    confined(&Deployment::usrpwd()).await;
}

#[tokio::test(flavor = "multi_thread")]
async fn robots_are_confined_to_their_own_keys_over_mutual_tls() {
    let deployment = Deployment::tls();
    confined(&deployment).await;
    stranger_may_do_nothing(&deployment).await;
}

/// A certificate the fleet's CA signed for a name no subject lists (`r3`) links, but the
/// router's default deny drops everything it sends and sends it nothing.
async fn stranger_may_do_nothing(dep: &Deployment) {
    let services = dep.login("services").await;
    let svc = services.session();
    let everything = subscribe(svc, "sarp/demo/**").await;
    let args = dep.args_with_cert("r1", "r3", bounded_connect(STEP));
    let stranger = step("r3", Bus::open(&args, "r3"))
        .await
        .unwrap_or_else(|e| panic!("r3: {e}"));
    assert!(
        stranger.wait_for_link(ARRIVE).await,
        "r3 (the fleet's CA, a name the ACL does not know) did not link"
    );
    let stranger_sees = subscribe(stranger.session(), "sarp/demo/**").await;
    for key in [
        "sarp/demo/robot/r3/observation",
        "sarp/demo/robot/r1/observation",
        "sarp/demo/tasks",
    ] {
        put(stranger.session(), key, "r3-denied").await;
    }
    let r1 = dep.login("r1").await;
    let (ok, mut seen) = put_until_received(
        r1.session(),
        "sarp/demo/robot/r1/status",
        "r1-control-3",
        &everything,
    )
    .await;
    assert!(ok, "the control message after r3's puts never arrived");
    seen.extend(drain(&everything, SETTLE).await);
    assert!(
        !seen.iter().any(|(_, p)| p == "r3-denied"),
        "r3 wrote into the fleet: {seen:?}"
    );
    // The services' command to r1 and task event reach r1 but not r3 (r3 subscribed first).
    let r1_commands = subscribe(r1.session(), "sarp/demo/robot/r1/command").await;
    let (ok, _) =
        put_until_received(svc, "sarp/demo/robot/r1/command", "svc-r1", &r1_commands).await;
    assert!(ok, "r1 never received the control command");
    put(svc, "sarp/demo/tasks", "svc-task").await;
    // (A session delivers its own puts to its own subscribers: only the services' count.)
    let got = drain(&stranger_sees, SETTLE).await;
    let foreign: Vec<_> = got.iter().filter(|(_, p)| p.starts_with("svc-")).collect();
    assert!(foreign.is_empty(), "r3 received fleet traffic: {foreign:?}");
    for bus in [stranger, r1, services] {
        bus.close().await;
    }
}

/// The rights table of `deployments/base-station/README.md`, checked through `dep`'s router.
async fn confined(dep: &Deployment) {
    let services = dep.login("services").await;
    let r1 = dep.login("r1").await;
    let r2 = dep.login("r2").await;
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
    for (what, args) in dep.intruders() {
        match timeout(STEP, Bus::open(&args, "intruder")).await {
            Err(_) => panic!("opening a client with {what} ({args:?}) did not end"),
            // Refused: the usrpwd handshake fails on every attempt.
            Ok(Err(_)) => {}
            Ok(Ok(bus)) => {
                assert!(
                    !bus.wait_for_link(Duration::from_secs(2)).await,
                    "a client with {what} linked ({args:?})"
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
    let relay = dep.login("perception-relay").await;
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

/// The TLS router's rights are the usrpwd router's, word for word: the same rules and policies,
/// the same subjects with each user name as a certificate common name; `sarp certs make`
/// issues a certificate for every name a subject lists; and each TLS client config presents
/// its own identity's certificate.
#[test]
fn the_tls_router_grants_what_the_usrpwd_router_grants() {
    let load = |path: &str| -> Value {
        let text = std::fs::read_to_string(repo_root().join(path)).unwrap();
        json5::from_str(&text).unwrap_or_else(|e| panic!("{path}: {e}"))
    };
    let usrpwd = load("deployments/base-station/router.json5");
    let tls = load("deployments/tls/router.json5");
    let acl = |v: &Value, k: &str| v["access_control"][k].clone();
    for part in ["enabled", "default_permission", "rules", "policies"] {
        assert_eq!(acl(&usrpwd, part), acl(&tls, part), "access_control.{part}");
    }
    let subjects = |v: &Value, names: &str| -> Vec<(String, Vec<String>)> {
        acl(v, "subjects")
            .as_array()
            .unwrap()
            .iter()
            .map(|s| {
                let list = s[names]
                    .as_array()
                    .unwrap_or_else(|| panic!("{s}: no {names}"));
                (
                    s["id"].as_str().unwrap().to_owned(),
                    list.iter()
                        .map(|n| n.as_str().unwrap().to_owned())
                        .collect(),
                )
            })
            .collect()
    };
    let by_user = subjects(&usrpwd, "usernames");
    assert_eq!(by_user, subjects(&tls, "cert_common_names"), "subjects");
    assert_eq!(
        tls["transport"]["link"]["tls"]["enable_mtls"],
        Value::Bool(true)
    );
    assert!(
        tls["transport"]["auth"].is_null(),
        "the TLS router needs no usrpwd"
    );

    let dir = tempfile::tempdir().unwrap();
    certs_make(dir.path(), &[]);
    for (_, names) in &by_user {
        for name in names {
            assert!(
                dir.path().join(format!("{name}.pem")).exists(),
                "sarp certs make issues no certificate for subject name {name}"
            );
            let client = load(&format!("deployments/tls/clients/{name}.json5"));
            let link = &client["transport"]["link"]["tls"];
            assert_eq!(
                link["connect_certificate"].as_str(),
                Some(format!("deployments/tls/certs/{name}.pem").as_str()),
                "{name}'s client config"
            );
            assert_eq!(
                link["connect_private_key"].as_str(),
                Some(format!("deployments/tls/certs/{name}.key").as_str())
            );
            assert_eq!(link["enable_mtls"], Value::Bool(true), "{name}");
        }
    }
}
