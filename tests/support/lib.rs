//! Helpers shared by the integration tests: locating binaries, child processes that are always
//! cleaned up, the repo's Python tools.

pub mod hostile;

use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::{Duration, Instant};

/// The repository root.
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// The directory cargo puts binaries in for this build (`<target>/<profile>`).
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("the test binary knows its path");
    // <target>/<profile>/deps/<test>-<hash>
    exe.parent()
        .and_then(Path::parent)
        .expect("test binaries live in <target>/<profile>/deps")
        .to_path_buf()
}

/// Path to a workspace binary. `cargo test --workspace` builds every binary that has an
/// integration test of its own (each binary package has a `tests/cli.rs`), in the same build
/// as these tests, so the binary is current. When only this package is tested and the binary is
/// missing, it is built once with the cargo that runs the tests.
///
/// `SARP_BIN_DIR`, when set, names a directory to take the binaries from instead (nothing is
/// built): for a target directory shared by several worktrees, where another build may
/// replace `<target>/debug/<name>` at any moment.
pub fn bin(package: &str, name: &str) -> PathBuf {
    if let Some(dir) = std::env::var_os("SARP_BIN_DIR") {
        let path = PathBuf::from(dir).join(name);
        assert!(path.exists(), "SARP_BIN_DIR has no {}", path.display());
        return path;
    }
    static BUILD: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _guard = BUILD.lock().unwrap_or_else(|p| p.into_inner());
    let path = bin_dir().join(name);
    if !path.exists() {
        let release = bin_dir().file_name().is_some_and(|p| p == "release");
        let mut cmd = Command::new(env!("CARGO"));
        cmd.current_dir(repo_root())
            .args(["build", "--quiet", "-p", package, "--bin", name]);
        if release {
            cmd.arg("--release");
        }
        let status = cmd.status().expect("cargo runs");
        assert!(
            status.success(),
            "cargo build -p {package} --bin {name} failed"
        );
    }
    assert!(path.exists(), "{} was not built", path.display());
    path
}

/// A child process that is killed when dropped, so a failing test leaves nothing behind.
pub struct ChildGuard {
    pub child: Option<Child>,
    pub name: String,
}

impl ChildGuard {
    pub fn spawn(name: &str, cmd: &mut Command) -> Self {
        let child = cmd
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        Self {
            child: Some(child),
            name: name.to_owned(),
        }
    }

    pub fn pid(&self) -> u32 {
        self.child.as_ref().map(Child::id).unwrap_or(0)
    }

    /// Sends SIGTERM and waits up to `timeout` for a clean exit; returns the exit code.
    pub fn terminate(&mut self, timeout: Duration) -> Option<i32> {
        let mut child = self.child.take()?;
        signal(child.id(), "TERM");
        let deadline = Instant::now() + timeout;
        loop {
            if let Ok(Some(status)) = child.try_wait() {
                return status.code();
            }
            if Instant::now() > deadline {
                let _ = child.kill();
                let _ = child.wait();
                panic!("{} did not exit within {timeout:?} of SIGTERM", self.name);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if let Some(mut child) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// Sends a signal with the system's `kill` (no libc dependency for one call).
pub fn signal(pid: u32, sig: &str) {
    let _ = Command::new("kill")
        .args([format!("-{sig}"), pid.to_string()])
        .status();
}

/// Whether the tests run in CI (`CI` set, as `.ci/run` and CI services set it, to anything
/// but `false` or nothing): there a test's real dependency (Python with its packages,
/// Chromium) missing is a failure, never a skip.
pub fn in_ci() -> bool {
    std::env::var("CI").is_ok_and(|v| !v.is_empty() && v != "false")
}

/// A test's half that needs a real dependency this machine lacks is passed over, outside CI
/// only: under CI ([`in_ci`]) it is a failure that names what is missing.
pub fn skip_outside_ci(what: &str) {
    assert!(
        !in_ci(),
        "CI is set, and {what}: the test cannot run its real dependency"
    );
    eprintln!("SKIPPED: {what}");
}

/// A Python interpreter that imports every one of `modules`: `SARP_PYTHON`, else the repo's
/// `.venv`. In CI ([`in_ci`]) its absence is a failure; elsewhere `None`, and the caller
/// skips its Python half with a message.
pub fn python_with(modules: &[&str]) -> Option<PathBuf> {
    let candidates = std::env::var_os("SARP_PYTHON")
        .map(PathBuf::from)
        .into_iter()
        .chain([repo_root().join(".venv/bin/python")]);
    let import = format!("import {}", modules.join(", "));
    for py in candidates {
        let ok = Command::new(&py)
            .args(["-c", &import])
            .output()
            .map(|o| o.status.success())
            .unwrap_or(false);
        if ok {
            return Some(py);
        }
    }
    assert!(
        !in_ci(),
        "CI is set but no Python that can `{import}` was found (set SARP_PYTHON; .ci/run makes \
         one with tests/scripts/requirements.txt)"
    );
    None
}

/// A Python interpreter with the `mcap` package ([`python_with`]).
pub fn python_with_mcap() -> Option<PathBuf> {
    python_with(&["mcap"])
}

/// A fresh fleet name per test, so concurrent tests never share keys.
pub fn unique_fleet(prefix: &str) -> String {
    static N: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    format!(
        "{prefix}-{}-{}",
        std::process::id(),
        N.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
    )
}

/// A Zenoh router on a free loopback port, and how a client reaches it: what a test of
/// sessions in one process opens first (multicast scouting off everywhere, one fleet).
pub struct LoopbackRouter {
    pub router: sarp_bus::Bus,
    /// `tcp/127.0.0.1:PORT`.
    pub endpoint: String,
    /// A client of the router: mode client, connect the endpoint, the fleet.
    pub client: sarp_bus::ZenohArgs,
}

/// Opens a [`LoopbackRouter`] for `fleet`.
pub async fn loopback_router(fleet: &str) -> LoopbackRouter {
    use sarp_bus::{free_port, loopback_endpoint, Bus, Mode, ZenohArgs};
    let endpoint = loopback_endpoint(free_port().expect("a free port"));
    let router = Bus::open(
        &ZenohArgs {
            mode: Some(Mode::Router),
            listen: vec![endpoint.clone()],
            no_multicast_scouting: true,
            fleet: fleet.to_owned(),
            ..Default::default()
        },
        "router",
    )
    .await
    .expect("the router opens");
    let client = ZenohArgs {
        mode: Some(Mode::Client),
        connect: vec![endpoint.clone()],
        no_multicast_scouting: true,
        fleet: fleet.to_owned(),
        ..Default::default()
    };
    LoopbackRouter {
        router,
        endpoint,
        client,
    }
}

/// Asks how many liveliness tokens match `pattern` until `settled(count)`; panics after `wait`
/// with `unsettled(count)`.
async fn wait_for_token_count(
    bus: &sarp_bus::Bus,
    pattern: &str,
    wait: Duration,
    settled: impl Fn(usize) -> bool,
    unsettled: impl Fn(usize) -> String,
) {
    let deadline = tokio::time::Instant::now() + wait;
    loop {
        let count = bus.alive_count(pattern).await.expect("a liveliness query");
        if settled(count) {
            return;
        }
        assert!(
            tokio::time::Instant::now() < deadline,
            "{}",
            unsettled(count)
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Waits until at least `n` liveliness tokens match `pattern`; panics after `wait`.
pub async fn wait_for_tokens(bus: &sarp_bus::Bus, pattern: &str, n: usize, wait: Duration) {
    wait_for_token_count(
        bus,
        pattern,
        wait,
        |count| count >= n,
        |count| format!("only {count} of {n} liveliness tokens on {pattern} within {wait:?}"),
    )
    .await
}

/// Waits until no liveliness token matches `pattern`; panics after `wait`. A session that has
/// closed has sent its undeclarations, but the router may not have applied them yet when the
/// next query reaches it, so a test that a token is gone asks until it is.
pub async fn wait_for_no_tokens(bus: &sarp_bus::Bus, pattern: &str, wait: Duration) {
    wait_for_token_count(
        bus,
        pattern,
        wait,
        |count| count == 0,
        |count| format!("{count} liveliness tokens on {pattern} still there after {wait:?}"),
    )
    .await
}

/// Waits until `bus` knows a subscription on `rec`'s first data message's key (a link alone
/// does not say that the other side's declarations have arrived; a put before them goes
/// nowhere): what a replay of `rec` into a subscriber waits for.
pub async fn wait_for_a_subscriber_of(bus: &sarp_bus::Bus, rec: &sarp_mcap::Recording) {
    let first = rec
        .messages
        .iter()
        .find(|m| !m.is_liveliness())
        .expect("a data message in the recording");
    bus.wait_for_subscribers(&first.topic, Duration::from_secs(20))
        .await
        .expect("the subscription reaches the replaying session");
}

/// Sends the services' warnings and errors (a task that failed, a robot lost, an answer
/// without its images) to stderr, for tests whose services run in the test's own process: a
/// rare failure in CI then comes with what the services said. Zenoh's own logs stay out
/// unless `RUST_LOG` asks for them. Installed once; later calls do nothing.
pub fn log_service_warnings() {
    sarp_bus::service::init_tracing_or("warn,zenoh=off,zenoh_transport=off,zenoh_link_tcp=off");
}

/// How a bus search ended and what its services counted out of the ordinary (rejections,
/// gaps, duplicates and every extra counter that is not zero): what an equivalence test
/// prints when the bus and the library disagree, so that a rare failure says why.
pub fn how_the_bus_ended(bus: &sarp_system::SearchReport) -> String {
    let mut out = format!(
        "the bus's task ended: {} after {} rounds, reported {:?}",
        bus.reason, bus.steps, bus.reported_location
    );
    for (name, s) in &bus.statuses {
        let mut counted: Vec<String> = [
            ("rejected", s.rejected),
            ("gaps", s.gaps),
            ("duplicates", s.duplicates),
        ]
        .iter()
        .filter(|(_, n)| *n > 0)
        .map(|(k, n)| format!("{k} {n}"))
        .collect();
        counted.extend(
            s.extra
                .iter()
                .filter(|(_, v)| *v != 0.0)
                .map(|(k, v)| format!("{k} {v}")),
        );
        if !counted.is_empty() {
            out.push_str(&format!("; {name}: {}", counted.join(", ")));
        }
    }
    out
}

/// What one search did, as the bus and the library both can tell it: (robot index, action
/// (`go_j`, `report_j`), waypoint it was taken from), in round then task order.
pub type Trajectory = Vec<(usize, String, u32)>;

/// A bus search's rows as (step, robot index in `robots`, action, at, observation), sorted by
/// step then robot: the library's order.
pub fn bus_rows(
    bus: &sarp_system::SearchReport,
    robots: &[String],
) -> Vec<(u32, usize, String, u32, String)> {
    let mut rows: Vec<_> = bus
        .rows
        .iter()
        .map(|r| {
            let i = robots.iter().position(|x| *x == r.robot);
            (
                r.step,
                i.expect("a robot of the task"),
                r.action.clone(),
                r.at,
                r.observation.clone(),
            )
        })
        .collect();
    rows.sort_by_key(|r| (r.0, r.1));
    rows
}

/// The [`Trajectory`] of [`bus_rows`].
pub fn bus_trajectory(rows: &[(u32, usize, String, u32, String)]) -> Trajectory {
    rows.iter()
        .map(|(_, r, a, at, _)| (*r, a.clone(), *at))
        .collect()
}

/// A library run's [`Trajectory`], in the bus's spelling.
pub fn library_trajectory(lib: &sarp_eval::TrialOutcome) -> Trajectory {
    lib.steps
        .iter()
        .map(|s| {
            let verb = if s.report { "report" } else { "go" };
            (s.robot, format!("{verb}_{}", s.waypoint), s.from as u32)
        })
        .collect()
}

/// The library run of a floor-plan trial (`sarp_eval::run_team_trial`), and the task the bus
/// runs for it (`sarp_system::plan_task`: the same placement, target and starts).
pub fn library_team_run(
    eval: &sarp_eval::Setup,
    system: &sarp_system::SystemSetup,
    plan: &str,
    robots: usize,
    seed: u64,
    method: sarp_agent::Method,
) -> (sarp_eval::TrialOutcome, sarp_system::PlannedTask) {
    let planned = sarp_system::plan_task(system, plan, None, robots, seed).unwrap();
    let draw = sarp_sim::TrialDraw::default();
    let spec = sarp_sim::sample_trial(&eval.world, plan, draw, seed, 0).unwrap();
    let starts: Vec<usize> = planned
        .spec
        .start_waypoints
        .iter()
        .map(|&s| s as usize)
        .collect();
    let lib = sarp_eval::run_team_trial(eval, &spec, method, &starts).unwrap();
    (lib, planned)
}

/// The library run of a building trial of `seed` with `robots` robots (SARP, sequential
/// coordination, the hierarchical plan), with the trial and the robots' starts it ran.
pub fn library_building_run(
    eval: &sarp_eval::Setup,
    house: &sarp_eval::building::House,
    table: &sarp_eval::building::RoomTypeTable,
    robots: usize,
    seed: u64,
) -> (
    sarp_sim::BuildingTrialSpec,
    Vec<usize>,
    sarp_eval::TrialOutcome,
) {
    use sarp_eval::building::{run_building_trial, team_starts, Planning};
    let draw = sarp_sim::TrialDraw::default();
    let spec =
        sarp_sim::sample_building_trial(&eval.world, &house.building, &house.map, draw, seed, 0)
            .unwrap();
    let starts = team_starts(spec.start, robots, house.len());
    let lib = run_building_trial(
        eval,
        house,
        table,
        &spec,
        sarp_agent::Method::Sarp,
        &starts,
        sarp_agent::Coordination::Sequential,
        Planning::Hierarchical,
    )
    .unwrap()
    .outcome;
    (spec, starts, lib)
}

/// Asserts that a bus search ended as the library run of the same trial did: the same
/// reported location, total cost and success.
pub fn assert_same_end(what: &str, bus: &sarp_system::SearchReport, lib: &sarp_eval::TrialOutcome) {
    // The account of the bus's end is written only for a failing assert.
    let ended = || how_the_bus_ended(bus);
    assert_eq!(
        bus.reported_location,
        lib.reported.map(|j| j as u32),
        "{what} ({})",
        ended()
    );
    assert!(
        (bus.total_cost - lib.cost).abs() < 1e-9,
        "{what}: cost {} on the bus, {} in the library ({})",
        bus.total_cost,
        lib.cost,
        ended()
    );
    assert_eq!(bus.found, lib.success, "{what} ({})", ended());
}

/// A `sarp launch` run whose processes are all up.
pub struct Launched {
    pub launcher: ChildGuard,
    /// The launcher's later stdout lines.
    pub lines: std::sync::mpsc::Receiver<String>,
    /// Process name -> pid, from the launcher's `started` lines.
    pub pids: std::collections::BTreeMap<String, u32>,
}

/// Runs `sarp launch DESCRIPTION --set ...` from the repo root with the logs in `log_dir`, and
/// waits (up to `wait`) for its "all N processes up" line; panics with what it printed if the
/// deployment fails or is late. The launcher is killed with the returned guard.
pub fn launch(description: &str, sets: &[String], log_dir: &Path, wait: Duration) -> Launched {
    use std::io::BufRead;
    let mut cmd = Command::new(bin("sarp", "sarp"));
    cmd.current_dir(repo_root())
        .env("SARP_DATA_DIR", data_dir())
        .args(["launch", description])
        .arg("--log-dir")
        .arg(log_dir)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::inherit());
    for s in sets {
        cmd.args(["--set", s]);
    }
    let mut launcher = ChildGuard::spawn("sarp launch", &mut cmd);
    let (tx, lines) = std::sync::mpsc::channel::<String>();
    let stdout = launcher.child.as_mut().and_then(|c| c.stdout.take());
    let stdout = stdout.expect("the launcher's stdout is piped");
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stdout)
            .lines()
            .map_while(Result::ok)
        {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let mut seen = Vec::new();
    let deadline = Instant::now() + wait;
    loop {
        let line = lines
            .recv_timeout(deadline.saturating_duration_since(Instant::now()))
            .unwrap_or_else(|_| {
                panic!("{description} did not come up in {wait:?}: {seen:#?}; logs in {log_dir:?}")
            });
        assert!(
            !line.contains("start-up failed"),
            "{line}: {seen:#?}; logs in {log_dir:?}"
        );
        let up = line.starts_with("launch: all ");
        seen.push(line);
        if up {
            break;
        }
    }
    let pids = seen
        .iter()
        .filter_map(|l| {
            let (name, pid) = l.strip_prefix("launch: started ")?.split_once(" (pid ")?;
            Some((name.to_owned(), pid.trim_end_matches(')').parse().ok()?))
        })
        .collect();
    Launched {
        launcher,
        lines,
        pids,
    }
}

/// Builds (if needed) every service binary a deployment description runs, next to `sarp`:
/// the launcher finds them there.
pub fn service_binaries() {
    bin("sarp", "sarp");
    for name in [
        "recorder",
        "perception-relay",
        "graph-fusion",
        "inference",
        "policy",
        "fleet-monitor",
        "sim-robot",
        "ros2-bridge",
    ] {
        bin(name, name);
    }
}

/// `sarp search ARGS --json` with every service embedded, run from the repo root on the
/// tests' data directory: the reference a deployment's task is compared with.
pub fn embedded_search(args: &[&str]) -> serde_json::Value {
    let out = Command::new(bin("sarp", "sarp"))
        .current_dir(repo_root())
        .env("SARP_DATA_DIR", data_dir())
        .arg("search")
        .args(args)
        .arg("--json")
        .output()
        .expect("sarp search runs");
    assert!(
        out.status.success(),
        "sarp search {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout.lines().last().unwrap_or_default();
    serde_json::from_str(line).unwrap_or_else(|e| panic!("sarp search {args:?}: {e}: {stdout}"))
}

/// The data directory the tests read (`sarp_testkit::data_dir`: `SARP_DATA_DIR`, else
/// `../shared/data` beside the repo).
pub fn data_dir() -> PathBuf {
    sarp_testkit::data_dir()
}

/// The evaluation's set-up, loaded once per test binary.
pub fn eval_setup() -> std::sync::Arc<sarp_eval::Setup> {
    static SETUP: std::sync::OnceLock<std::sync::Arc<sarp_eval::Setup>> =
        std::sync::OnceLock::new();
    SETUP
        .get_or_init(|| {
            let t0 = Instant::now();
            let s = sarp_eval::Setup::load(sarp_eval::SetupConfig {
                data_dir: Some(data_dir()),
                ..Default::default()
            })
            .expect("the data directory loads");
            eprintln!("setup loaded in {:.1} s", t0.elapsed().as_secs_f64());
            std::sync::Arc::new(s)
        })
        .clone()
}

/// What the embedded services share, made of the evaluation's parts (one load per test
/// binary, and the library runs and the services share one policy cache).
pub fn system_setup() -> std::sync::Arc<sarp_system::SystemSetup> {
    static SETUP: std::sync::OnceLock<std::sync::Arc<sarp_system::SystemSetup>> =
        std::sync::OnceLock::new();
    SETUP
        .get_or_init(|| {
            let s = eval_setup();
            std::sync::Arc::new(sarp_system::SystemSetup {
                world: s.world.clone(),
                planner: s.planner.clone(),
                datasets: inference::Datasets {
                    bias: s.context_data.clone(),
                    prior: s.prior_data.clone(),
                },
                detector: s.detector.clone(),
                model: s.config.model(),
            })
        })
        .clone()
}

/// Headless Chromium for the dashboard test: `SARP_CHROMIUM`, else `chromium` on the path
/// (Debian's `chromium`, installed by `.ci/run`). Missing, it is a failure that says how to
/// install it, unless `SARP_SKIP_BROWSER=1` says to skip (then `None`), which CI ([`in_ci`])
/// refuses.
pub fn chromium() -> Option<PathBuf> {
    let candidates = std::env::var_os("SARP_CHROMIUM")
        .map(PathBuf::from)
        .into_iter()
        .chain(["chromium", "chromium-browser"].map(PathBuf::from));
    for c in candidates {
        let ok = Command::new(&c)
            .arg("--version")
            .output()
            .map(|o| o.status.success())
            .unwrap_or(false);
        if ok {
            return Some(c);
        }
    }
    let skip = std::env::var("SARP_SKIP_BROWSER").is_ok_and(|v| v == "1");
    assert!(
        skip && !in_ci(),
        "no headless Chromium: install Debian's `chromium` (apt-get install -y chromium; .ci/run \
         does) or set SARP_CHROMIUM=PATH; SARP_SKIP_BROWSER=1 skips the browser checks, except in \
         CI"
    );
    None
}

/// Runs headless Chromium on `url` with `args` (e.g. `--dump-dom`, `--screenshot=FILE`,
/// `--virtual-time-budget=MS`, which never runs out while a page holds a stream open), in its
/// own throw-away profile, and returns its stdout; panics if it fails or takes over 90 s.
pub fn chromium_run(chromium: &Path, url: &str, args: &[String]) -> String {
    let profile = tempfile::tempdir().expect("a temporary Chromium profile");
    let mut cmd = Command::new(chromium);
    cmd.args([
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-dev-shm-usage",
        "--no-first-run",
        "--hide-scrollbars",
    ])
    .arg(format!("--user-data-dir={}", profile.path().display()))
    .args(args)
    .arg(url)
    .stdout(std::process::Stdio::piped())
    .stderr(std::process::Stdio::piped());
    let child = ChildGuard::spawn("chromium", &mut cmd);
    let pid = child.pid();
    let (tx, rx) = std::sync::mpsc::channel();
    let mut child = child;
    let c = child.child.take().expect("spawned");
    std::thread::spawn(move || {
        let _ = tx.send(c.wait_with_output());
    });
    let out = match rx.recv_timeout(Duration::from_secs(90)) {
        Ok(out) => out.expect("chromium runs"),
        Err(_) => {
            signal(pid, "KILL");
            panic!("chromium on {url} took over 90 s");
        }
    };
    assert!(
        out.status.success(),
        "chromium {args:?} {url} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}
