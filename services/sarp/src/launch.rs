//! `sarp launch DEPLOYMENT.deploy.json5 [--host NAME]...`: starts the processes a deployment
//! description gives for this machine as separate OS processes, waits until each is up (its
//! liveliness token), reports any that dies, and stops them all cleanly on Ctrl-C or SIGTERM.
//!
//! A description (see `deployments/demo.deploy.json5`) names `{variables}` with defaults,
//! the launcher's own Zenoh arguments (`monitor`, to watch liveliness), and per host the
//! processes: the command line, the liveliness key that says it is up, and whether it must be
//! up before the others start (the router). Relative paths are relative to the current
//! directory: run it from the repository root, as the configs under `deployments/` assume.

use anyhow::{anyhow, bail, Context};
use clap::{Args, Parser};
use sarp_bus::ZenohArgs;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// A progress line on stdout. A closed stdout (a supervisor or pipe gone) must not take the
/// launcher down before it has stopped its processes, so write errors are ignored.
/// Launcher lines go to stdout (scripts and tests read them), except when another command
/// brings a deployment up for itself ([`up`]) and keeps its stdout for its own output.
static SAY_ON_STDERR: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        if SAY_ON_STDERR.load(std::sync::atomic::Ordering::Relaxed) {
            let _ = writeln!(std::io::stderr(), $($arg)*);
        } else {
            let _ = writeln!(std::io::stdout(), $($arg)*);
        }
    }};
}

#[derive(Debug, Args)]
pub struct LaunchArgs {
    /// The deployment description (JSON5).
    description: PathBuf,
    /// Start the processes of this host only (repeatable; default: every host, all on this
    /// machine, as the integration test does).
    #[arg(long, value_name = "NAME")]
    host: Vec<String>,
    /// Override a variable of the description: `--set router=tcp/10.0.0.2:7447` (repeatable).
    #[arg(long = "set", value_name = "NAME=VALUE")]
    set: Vec<String>,
    /// Write each process's stdout and stderr to DIR/<name>.log instead of the terminal.
    #[arg(long, value_name = "DIR")]
    log_dir: Option<PathBuf>,
    /// How long processes may take to come up.
    #[arg(long, default_value_t = 90)]
    ready_timeout_s: u64,
    /// How long a process may take to stop after SIGTERM before it is killed.
    #[arg(long, default_value_t = 10)]
    grace_s: u64,
    /// Stop everything when one process exits (for supervisors such as systemd, which then
    /// restart the whole host). Default: report it and keep the others running.
    #[arg(long)]
    stop_on_exit: bool,
    /// Print the processes that would be started, with variables filled in, and exit.
    #[arg(long)]
    dry_run: bool,
}

/// A deployment description, as written in the file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Deployment {
    /// Defaults of the `{name}` variables used in the strings below.
    #[serde(default)]
    pub vars: BTreeMap<String, String>,
    /// The launcher's own Zenoh arguments (as on a command line), to watch liveliness.
    pub monitor: Vec<String>,
    /// Per host, its processes in start order.
    pub hosts: BTreeMap<String, Vec<ProcessSpec>>,
}

/// One process of a host.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ProcessSpec {
    pub name: String,
    /// Program and arguments. A program without `/` is looked up next to the `sarp` binary
    /// first (a cargo build puts every binary of the workspace there), then on `PATH`.
    pub run: Vec<String>,
    /// The liveliness key expression whose token says the process is up. None: up once its
    /// Zenoh router link is (for the router itself) or once started.
    #[serde(default)]
    pub ready: Option<String>,
    /// Start it, and wait until it is up, before the other processes.
    #[serde(default)]
    pub first: bool,
    /// Extra environment variables.
    #[serde(default)]
    pub env: BTreeMap<String, String>,
    /// What to do when it exits: `never` (the default: report it) or `on-failure` (start it
    /// again, with a back-off, unless it exited with status 0). May be a `{variable}`.
    #[serde(default)]
    pub restart: Option<String>,
}

/// When the launcher starts a process again after it exited.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Restart {
    /// Never: an exit is reported (and with `--stop-on-exit` stops everything).
    #[default]
    Never,
    /// After an exit with a status other than 0 (a crash, a signal), with a back-off.
    OnFailure,
}

impl Restart {
    fn parse(s: Option<&str>) -> Result<Self, String> {
        match s {
            None | Some("never") => Ok(Restart::Never),
            Some("on-failure") => Ok(Restart::OnFailure),
            Some(other) => Err(format!(
                "restart {other:?}: expected \"never\" (the default) or \"on-failure\""
            )),
        }
    }
}

impl ProcessSpec {
    /// Its restart policy (checked by [`Deployment::parse`]).
    pub fn restart_policy(&self) -> Restart {
        Restart::parse(self.restart.as_deref()).unwrap_or_default()
    }
}

/// The delay before a crashed process is started again: `initial` after its first crash (or
/// after it stayed up for `reset_after`), doubled after each crash that follows sooner, up to
/// `cap`. Plain arithmetic, no clock: the launcher passes how long the process was up.
#[derive(Debug, Clone)]
pub struct Backoff {
    pub initial: Duration,
    pub cap: Duration,
    pub reset_after: Duration,
    last: Option<Duration>,
}

impl Default for Backoff {
    fn default() -> Self {
        Self {
            initial: Duration::from_millis(500),
            cap: Duration::from_secs(10),
            reset_after: Duration::from_secs(30),
            last: None,
        }
    }
}

impl Backoff {
    /// The delay before the next start of a process that crashed after being up for `uptime`.
    pub fn next(&mut self, uptime: Duration) -> Duration {
        let delay = match self.last {
            Some(last) if uptime < self.reset_after => (last * 2).min(self.cap),
            _ => self.initial,
        };
        self.last = Some(delay);
        delay
    }
}

/// Fills `{name}` from `vars`; `{{` is a literal brace. An unknown name is an error.
pub fn substitute(s: &str, vars: &BTreeMap<String, String>) -> Result<String, String> {
    let mut out = String::new();
    let mut rest = s;
    while let Some(i) = rest.find(['{', '}']) {
        out.push_str(&rest[..i]);
        let c = rest.as_bytes()[i];
        if rest[i + 1..].starts_with(c as char) {
            out.push(c as char);
            rest = &rest[i + 2..];
            continue;
        }
        if c == b'}' {
            return Err(format!("unmatched '}}' in {s:?}"));
        }
        let end = rest[i..]
            .find('}')
            .ok_or_else(|| format!("unclosed '{{' in {s:?}"))?;
        let name = &rest[i + 1..i + end];
        let value = vars
            .get(name)
            .ok_or_else(|| format!("unknown variable {{{name}}} in {s:?}"))?;
        out.push_str(value);
        rest = &rest[i + end + 1..];
    }
    out.push_str(rest);
    Ok(out)
}

impl Deployment {
    /// Parses a description; errors name the file and the place.
    pub fn parse(text: &str, origin: &str) -> anyhow::Result<Self> {
        let d: Deployment = json5::from_str(text).map_err(|e| anyhow!("{origin}: {e}"))?;
        for (host, procs) in &d.hosts {
            for (i, p) in procs.iter().enumerate() {
                if p.run.is_empty() {
                    bail!("{origin}: hosts.{host}[{i}] ({}): `run` is empty", p.name);
                }
                // A `{variable}` is checked once it is filled in (`resolve`).
                let literal = p.restart.as_deref().filter(|r| !r.contains('{'));
                if let Err(e) = Restart::parse(literal) {
                    bail!("{origin}: hosts.{host}[{i}] ({}): {e}", p.name);
                }
            }
        }
        Ok(d)
    }

    /// The processes of the chosen hosts (all when `hosts` is empty), variables filled in.
    pub fn resolve(
        &self,
        hosts: &[String],
        overrides: &[String],
    ) -> anyhow::Result<(Vec<String>, Vec<ProcessSpec>)> {
        let mut vars = self.vars.clone();
        for o in overrides {
            let (k, v) = o
                .split_once('=')
                .filter(|(k, _)| !k.is_empty())
                .ok_or_else(|| anyhow!("--set {o:?}: expected NAME=VALUE"))?;
            if !vars.contains_key(k) {
                bail!(
                    "--set {k}: the description has no variable {k:?} (it has: {})",
                    vars.keys().cloned().collect::<Vec<_>>().join(", ")
                );
            }
            vars.insert(k.to_owned(), v.to_owned());
        }
        for h in hosts {
            if !self.hosts.contains_key(h) {
                bail!(
                    "--host {h}: not in the description (hosts: {})",
                    self.hosts.keys().cloned().collect::<Vec<_>>().join(", ")
                );
            }
        }
        let sub = |s: &str, what: &str| substitute(s, &vars).map_err(|e| anyhow!("{what}: {e}"));
        let monitor = self
            .monitor
            .iter()
            .map(|a| sub(a, "monitor"))
            .collect::<anyhow::Result<Vec<_>>>()?;
        let mut out = Vec::new();
        for (host, procs) in &self.hosts {
            if !hosts.is_empty() && !hosts.contains(host) {
                continue;
            }
            for p in procs {
                let what = format!("hosts.{host}.{}", p.name);
                out.push(ProcessSpec {
                    name: sub(&p.name, &what)?,
                    run: p
                        .run
                        .iter()
                        .map(|a| sub(a, &what))
                        .collect::<anyhow::Result<_>>()?,
                    ready: p.ready.as_deref().map(|r| sub(r, &what)).transpose()?,
                    first: p.first,
                    env: p
                        .env
                        .iter()
                        .map(|(k, v)| Ok((k.clone(), sub(v, &what)?)))
                        .collect::<anyhow::Result<_>>()?,
                    restart: p.restart.as_deref().map(|r| sub(r, &what)).transpose()?,
                });
                let last = out.last().expect("just pushed");
                if let Err(e) = Restart::parse(last.restart.as_deref()) {
                    bail!("{what}: {e}");
                }
            }
        }
        let mut names = std::collections::BTreeSet::new();
        for p in &out {
            if !names.insert(p.name.clone()) {
                bail!("two processes are named {:?}", p.name);
            }
        }
        Ok((monitor, out))
    }
}

#[derive(Debug, Parser)]
#[command(name = "monitor")]
struct MonitorArgs {
    #[command(flatten)]
    zenoh: ZenohArgs,
}

struct Running {
    spec: ProcessSpec,
    child: Child,
    exited: Option<ExitStatus>,
    started: Instant,
    backoff: Backoff,
    /// When it is to be started again (`restart: on-failure` after a crash).
    restart_at: Option<Instant>,
    restarts: u32,
}

fn program(name: &str) -> PathBuf {
    if name.contains('/') {
        return PathBuf::from(name);
    }
    if let Some(dir) = std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().map(Path::to_path_buf))
    {
        let candidate = dir.join(name);
        if candidate.is_file() {
            return candidate;
        }
    }
    PathBuf::from(name)
}

/// Starts one process; says so on stdout (with its pid, which tests and scripts read).
/// A restart (`again`) appends to the process's log file instead of starting a new one, so the
/// crashed run's last lines stay.
fn start(spec: &ProcessSpec, log_dir: Option<&Path>, again: bool) -> anyhow::Result<Running> {
    let mut cmd = Command::new(program(&spec.run[0]));
    cmd.args(&spec.run[1..])
        .envs(&spec.env)
        .stdin(Stdio::null());
    if let Some(dir) = log_dir {
        let path = dir.join(format!("{}.log", spec.name.replace('/', "_")));
        let file = std::fs::OpenOptions::new()
            .create(true)
            .write(true)
            .append(again)
            .truncate(!again)
            .open(&path)
            .with_context(|| format!("creating log file {}", path.display()))?;
        cmd.stdout(file.try_clone()?).stderr(file);
    }
    #[cfg(target_os = "linux")]
    {
        use std::os::unix::process::CommandExt;
        // SAFETY: only async-signal-safe calls between fork and exec. Its own process group
        // keeps a terminal's Ctrl-C from reaching it before the launcher stops it in order;
        // the parent-death signal takes it down if the launcher itself is killed.
        unsafe {
            cmd.pre_exec(|| {
                libc::setpgid(0, 0);
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                Ok(())
            });
        }
    }
    let child = cmd
        .spawn()
        .with_context(|| format!("starting {} ({})", spec.name, spec.run.join(" ")))?;
    say!("launch: started {} (pid {})", spec.name, child.id());
    Ok(Running {
        spec: spec.clone(),
        child,
        exited: None,
        started: Instant::now(),
        backoff: Backoff::default(),
        restart_at: None,
        restarts: 0,
    })
}

fn signal(child: &Child, sig: i32) {
    // SAFETY: kill(2) on a pid we own.
    unsafe {
        libc::kill(child.id() as libc::pid_t, sig);
    }
}

fn status_str(s: &ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (s.code(), s.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(sig)) => format!("signal {sig}"),
        _ => "unknown status".into(),
    }
}

/// Checks every running child; returns those that exited since the last call.
fn reap(running: &mut [Running]) -> Vec<(String, ExitStatus)> {
    let mut out = Vec::new();
    for r in running.iter_mut().filter(|r| r.exited.is_none()) {
        if let Ok(Some(s)) = r.child.try_wait() {
            r.exited = Some(s);
            out.push((r.spec.name.clone(), s));
        }
    }
    out
}

/// Reaps the children that exited, schedules a restart (with its back-off) of those whose
/// policy is `on-failure` and that did not exit with status 0, starts those that are due, and
/// returns the names of the others that exited (failures to report).
fn supervise(running: &mut [Running], log_dir: Option<&Path>) -> Vec<String> {
    let mut failures = Vec::new();
    let now = Instant::now();
    for r in running.iter_mut() {
        if r.exited.is_some() {
            continue;
        }
        let Ok(Some(status)) = r.child.try_wait() else {
            continue;
        };
        r.exited = Some(status);
        let name = &r.spec.name;
        if r.spec.restart_policy() == Restart::OnFailure && !status.success() {
            let delay = r.backoff.next(now.duration_since(r.started));
            r.restarts += 1;
            r.restart_at = Some(now + delay);
            say!(
                "launch: {name} exited ({}); restarting in {:.1} s (restart {})",
                status_str(&status),
                delay.as_secs_f64(),
                r.restarts
            );
            tracing::warn!(process = name, status = %status_str(&status), delay_s = delay.as_secs_f64(), restart = r.restarts, "process crashed; restarting");
        } else {
            say!(
                "launch: {name} exited unexpectedly ({})",
                status_str(&status)
            );
            tracing::error!(process = name, status = %status_str(&status), "process exited");
            failures.push(name.clone());
        }
    }
    for r in running.iter_mut() {
        if r.restart_at.is_none_or(|t| t > now) {
            continue;
        }
        match start(&r.spec, log_dir, true) {
            Ok(new) => {
                r.child = new.child;
                r.started = new.started;
                r.exited = None;
                r.restart_at = None;
            }
            Err(e) => {
                let delay = r.backoff.next(Duration::ZERO);
                say!(
                    "launch: {} could not be restarted ({e:#}); trying again in {:.1} s",
                    r.spec.name,
                    delay.as_secs_f64()
                );
                r.restart_at = Some(now + delay);
            }
        }
    }
    failures
}

/// How long the launcher waits, after a process with a `ready` key has exited, for the router
/// to drop that process's token before it stops the next one.
const TOKEN_GONE_WAIT: Duration = Duration::from_secs(2);

/// Stops children in reverse start order: SIGTERM, then SIGKILL after the grace period.
/// Returns whether every one exited cleanly (code 0).
///
/// With `hub` (the launcher's session), after each process with a `ready` key has exited the
/// next one is stopped only once the router no longer holds that token (up to
/// [`TOKEN_GONE_WAIT`]): a recorder started before that process so still runs when the router
/// forwards the token's deletion, and its recording holds the going of every process started
/// after it (of their `ready` tokens).
async fn stop_all(running: &mut [Running], grace: Duration, hub: Option<&sarp_bus::Bus>) -> bool {
    let mut clean = true;
    for r in running.iter_mut().rev() {
        if r.exited.is_some() {
            continue;
        }
        signal(&r.child, libc::SIGTERM);
        let status = match exit_within(&mut r.child, grace).await {
            Some(s) => s,
            None => {
                eprintln!(
                    "launch: {} did not stop within {grace:?}; killing it",
                    r.spec.name
                );
                let _ = r.child.kill();
                // SIGKILL is not refused; the bound only guards against a wedged kernel.
                match exit_within(&mut r.child, Duration::from_secs(5)).await {
                    Some(s) => s,
                    None => {
                        eprintln!("launch: {} could not be reaped after SIGKILL", r.spec.name);
                        clean = false;
                        continue;
                    }
                }
            }
        };
        clean &= status.success();
        say!("launch: {} stopped ({})", r.spec.name, status_str(&status));
        r.exited = Some(status);
        if let (Some(hub), Some(key)) = (hub, &r.spec.ready) {
            let deadline = Instant::now() + TOKEN_GONE_WAIT;
            // A failed query (the router is gone) ends the wait: there is no one to tell.
            while let Ok(n) = hub.alive_count(key).await {
                if n == 0 || Instant::now() >= deadline {
                    if n > 0 {
                        tracing::warn!(
                            "{}'s token {key} still there {TOKEN_GONE_WAIT:?} after it stopped",
                            r.spec.name
                        );
                    }
                    break;
                }
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        }
    }
    clean
}

/// The child's exit status once it has exited, or `None` after `wait` (or if it cannot be
/// asked): polled, so that the runtime's thread is never blocked on `wait(2)`.
async fn exit_within(child: &mut Child, wait: Duration) -> Option<ExitStatus> {
    let deadline = Instant::now() + wait;
    loop {
        match child.try_wait() {
            Ok(Some(s)) => return Some(s),
            Ok(None) if Instant::now() < deadline => {
                tokio::time::sleep(Duration::from_millis(20)).await
            }
            _ => return None,
        }
    }
}

pub fn run(args: &LaunchArgs) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(&args.description)
        .with_context(|| format!("reading {}", args.description.display()))?;
    let deployment = Deployment::parse(&text, &args.description.display().to_string())?;
    let (monitor, procs) = deployment.resolve(&args.host, &args.set)?;
    if procs.is_empty() {
        bail!("no processes to start");
    }
    let monitor = MonitorArgs::try_parse_from(std::iter::once("monitor".to_owned()).chain(monitor))
        .map_err(|e| anyhow!("monitor arguments of {}: {e}", args.description.display()))?
        .zenoh;
    if args.dry_run {
        for p in &procs {
            say!(
                "{}{}: {}{}",
                p.name,
                if p.first { " (first)" } else { "" },
                p.run.join(" "),
                p.ready
                    .as_ref()
                    .map(|r| format!("  [ready: {r}]"))
                    .unwrap_or_default()
            );
        }
        return Ok(());
    }
    if let Some(dir) = &args.log_dir {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    crate::runtime()?.block_on(launch(args, monitor, procs))
}

/// A deployment brought up by this process for a command of its own (`sarp bench soak`): its
/// processes, and the launcher's session on the deployment's bus.
pub(crate) struct Deployed {
    running: Vec<Running>,
    pub hub: sarp_bus::Bus,
}

/// Brings up every process of `description` (with `set` overrides, logs in `log_dir`) as
/// `sarp launch` does, and returns once all are up; on failure stops what it started.
pub(crate) async fn up(
    description: &Path,
    set: &[String],
    log_dir: &Path,
) -> anyhow::Result<Deployed> {
    SAY_ON_STDERR.store(true, std::sync::atomic::Ordering::Relaxed);
    let text = std::fs::read_to_string(description)
        .with_context(|| format!("reading {}", description.display()))?;
    let deployment = Deployment::parse(&text, &description.display().to_string())?;
    let (monitor, procs) = deployment.resolve(&[], set)?;
    let monitor = MonitorArgs::try_parse_from(std::iter::once("monitor".to_owned()).chain(monitor))
        .map_err(|e| anyhow!("monitor arguments of {}: {e}", description.display()))?
        .zenoh;
    std::fs::create_dir_all(log_dir).with_context(|| format!("creating {}", log_dir.display()))?;
    let args = LaunchArgs {
        description: description.to_owned(),
        host: Vec::new(),
        set: set.to_vec(),
        log_dir: Some(log_dir.to_owned()),
        ready_timeout_s: 90,
        grace_s: 10,
        stop_on_exit: false,
        dry_run: false,
    };
    let (_never, shutdown) = sarp_bus::service::Shutdown::new();
    let mut running = Vec::new();
    match bring_up(&args, &monitor, &procs, &mut running, &shutdown).await {
        Ok(hub) => Ok(Deployed { running, hub }),
        Err(e) => {
            stop_all(&mut running, Duration::from_secs(10), None).await;
            Err(e.context(format!(
                "bringing up {} (logs in {})",
                description.display(),
                log_dir.display()
            )))
        }
    }
}

impl Deployed {
    /// (process name, pid) of every process started.
    pub(crate) fn pids(&self) -> Vec<(String, u32)> {
        self.running
            .iter()
            .map(|r| (r.spec.name.clone(), r.child.id()))
            .collect()
    }

    /// The names of processes that have exited since they were started.
    pub(crate) fn exited(&mut self) -> Vec<String> {
        reap(&mut self.running);
        self.running
            .iter()
            .filter(|r| r.exited.is_some())
            .map(|r| r.spec.name.clone())
            .collect()
    }

    /// Stops every process (SIGTERM, then SIGKILL after 10 s); whether all exited cleanly.
    pub(crate) async fn down(mut self) -> bool {
        let clean = stop_all(&mut self.running, Duration::from_secs(10), Some(&self.hub)).await;
        self.hub.close().await;
        clean
    }
}

async fn launch(
    args: &LaunchArgs,
    monitor: ZenohArgs,
    procs: Vec<ProcessSpec>,
) -> anyhow::Result<()> {
    let shutdown = sarp_bus::service::Shutdown::on_signals();
    let mut running: Vec<Running> = Vec::new();
    let grace = Duration::from_secs(args.grace_s);
    let result = bring_up(args, &monitor, &procs, &mut running, &shutdown).await;
    let (hub, up) = match result {
        Ok(hub) => (Some(hub), true),
        Err(e) => {
            eprintln!("launch: start-up failed: {e:#}");
            (None, false)
        }
    };
    let mut failures = Vec::new();
    if up {
        say!("launch: all {} processes up", running.len());
        loop {
            tokio::select! {
                _ = shutdown.wait() => break,
                _ = tokio::time::sleep(Duration::from_millis(200)) => {}
            }
            failures.extend(supervise(&mut running, args.log_dir.as_deref()));
            if args.stop_on_exit && !failures.is_empty() {
                break;
            }
            if running
                .iter()
                .all(|r| r.exited.is_some() && r.restart_at.is_none())
            {
                break;
            }
        }
    }
    let clean = stop_all(&mut running, grace, hub.as_ref()).await;
    if let Some(hub) = hub {
        hub.close().await;
    }
    say!("launch: stopped");
    if !up {
        bail!("the deployment did not come up");
    }
    if !failures.is_empty() {
        bail!("processes exited unexpectedly: {}", failures.join(", "));
    }
    if !clean {
        bail!("some processes did not stop cleanly");
    }
    Ok(())
}

async fn bring_up(
    args: &LaunchArgs,
    monitor: &ZenohArgs,
    procs: &[ProcessSpec],
    running: &mut Vec<Running>,
    shutdown: &sarp_bus::service::Shutdown,
) -> anyhow::Result<sarp_bus::Bus> {
    let deadline = tokio::time::Instant::now() + Duration::from_secs(args.ready_timeout_s);
    let log_dir = args.log_dir.as_deref();
    for p in procs.iter().filter(|p| p.first) {
        running.push(start(p, log_dir, false)?);
    }
    // The router may not listen yet: a client config with the default single attempt fails
    // `open`, one that waits without end blocks in it. Retry the first, bound the second.
    let hub = loop {
        let attempt = tokio::select! {
            hub = sarp_bus::Bus::open(monitor, "launcher") => Some(hub),
            _ = tokio::time::sleep_until(deadline) => None,
        };
        match attempt {
            Some(Ok(hub)) => break hub,
            Some(Err(e)) if tokio::time::Instant::now() < deadline && !shutdown.is_triggered() => {
                check_alive(running)?;
                tracing::debug!("the launcher's session did not open yet: {e}");
                tokio::time::sleep(Duration::from_millis(200)).await;
            }
            Some(Err(e)) => return Err(e.into()),
            None => {
                check_alive(running)?;
                bail!(
                    "the launcher's Zenoh session did not open within {:?}",
                    Duration::from_secs(args.ready_timeout_s)
                );
            }
        }
    };
    // The first processes are up once the launcher has a link (the router accepts it).
    if procs.iter().any(|p| p.first && p.ready.is_none()) {
        loop {
            if hub.link_count().await > 0 {
                break;
            }
            check_alive(running)?;
            if tokio::time::Instant::now() > deadline || shutdown.is_triggered() {
                bail!(
                    "no Zenoh link to the router within {:?}",
                    Duration::from_secs(args.ready_timeout_s)
                );
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }
    wait_ready(&hub, running, deadline, shutdown).await?;
    for p in procs.iter().filter(|p| !p.first) {
        running.push(start(p, log_dir, false)?);
    }
    wait_ready(&hub, running, deadline, shutdown).await?;
    Ok(hub)
}

fn check_alive(running: &mut [Running]) -> anyhow::Result<()> {
    if let Some((name, status)) = reap(running).into_iter().next() {
        bail!("{name} exited during start-up ({})", status_str(&status));
    }
    Ok(())
}

async fn wait_ready(
    hub: &sarp_bus::Bus,
    running: &mut [Running],
    deadline: tokio::time::Instant,
    shutdown: &sarp_bus::service::Shutdown,
) -> anyhow::Result<()> {
    let mut pending: Vec<(String, String)> = running
        .iter()
        .filter_map(|r| r.spec.ready.clone().map(|k| (r.spec.name.clone(), k)))
        .collect();
    while !pending.is_empty() {
        let mut still = Vec::new();
        for (name, key) in pending {
            if hub.alive_count(&key).await? > 0 {
                say!("launch: {name} is up ({key})");
            } else {
                still.push((name, key));
            }
        }
        pending = still;
        if pending.is_empty() {
            break;
        }
        check_alive(running)?;
        if shutdown.is_triggered() {
            bail!("interrupted during start-up");
        }
        if tokio::time::Instant::now() > deadline {
            bail!(
                "not up in time: {}",
                pending
                    .iter()
                    .map(|(n, k)| format!("{n} (no token on {k})"))
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const DESC: &str = r#"{
        vars: { router: "tcp/127.0.0.1:7447", fleet: "demo" },
        monitor: ["--mode", "client", "--connect", "{router}", "--fleet", "{fleet}"],
        hosts: {
            base: [
                { name: "router", run: ["sarp", "router", "--listen", "{router}"], first: true },
                { name: "policy", run: ["policy", "--connect", "{router}"], ready: "sarp/{fleet}/service/policy/0/alive" },
            ],
            r1: [ { name: "sim-robot-r1", run: ["sim-robot", "--robot", "r1"], env: { RUST_LOG: "info" } } ],
        },
    }"#;

    #[test]
    fn variables_are_filled_and_overridden() {
        let d = Deployment::parse(DESC, "test").unwrap();
        let (monitor, procs) = d
            .resolve(&["base".into()], &["router=tcp/127.0.0.1:9999".into()])
            .unwrap();
        assert_eq!(monitor[3], "tcp/127.0.0.1:9999");
        assert_eq!(procs.len(), 2);
        assert_eq!(
            procs[0].run,
            vec!["sarp", "router", "--listen", "tcp/127.0.0.1:9999"]
        );
        assert!(procs[0].first);
        assert_eq!(
            procs[1].ready.as_deref(),
            Some("sarp/demo/service/policy/0/alive")
        );
        let (_, all) = d.resolve(&[], &[]).unwrap();
        assert_eq!(all.len(), 3);
        assert_eq!(all[2].env["RUST_LOG"], "info");
    }

    #[test]
    fn mistakes_are_named() {
        let d = Deployment::parse(DESC, "test").unwrap();
        let e = d.resolve(&["nope".into()], &[]).unwrap_err().to_string();
        assert!(e.contains("--host nope") && e.contains("base, r1"), "{e}");
        let e = d.resolve(&[], &["routr=x".into()]).unwrap_err().to_string();
        assert!(e.contains("routr"), "{e}");
        let e = d.resolve(&[], &["router".into()]).unwrap_err().to_string();
        assert!(e.contains("NAME=VALUE"), "{e}");
        let bad = DESC.replace("{fleet}\"]", "{flee}\"]");
        let e = Deployment::parse(&bad, "test")
            .unwrap()
            .resolve(&[], &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("{flee}"), "{e}");
        let e = Deployment::parse("{ hosts: {}, monitr: [] }", "d.json5")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("d.json5:") && e.contains("monitr"), "{e}");
        let e = Deployment::parse(
            r#"{ monitor: [], hosts: { a: [ { name: "x", run: [] } ] } }"#,
            "d.json5",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("hosts.a[0] (x)"), "{e}");
    }

    #[test]
    fn restart_policies_are_read_and_a_bad_one_is_named() {
        let d = Deployment::parse(
            r#"{ monitor: [], hosts: { a: [
                { name: "x", run: ["x"], restart: "on-failure" },
                { name: "y", run: ["y"], restart: "never" },
                { name: "z", run: ["z"] } ] } }"#,
            "d.json5",
        )
        .unwrap();
        let (_, procs) = d.resolve(&[], &[]).unwrap();
        let policies: Vec<Restart> = procs.iter().map(ProcessSpec::restart_policy).collect();
        assert_eq!(
            policies,
            [Restart::OnFailure, Restart::Never, Restart::Never]
        );
        let e = Deployment::parse(
            r#"{ monitor: [], hosts: { a: [ { name: "ok", run: ["x"] }, { name: "x", run: ["x"], restart: "always" } ] } }"#,
            "d.json5",
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.starts_with("d.json5: hosts.a[1] (x): restart \"always\"")
                && e.contains("on-failure"),
            "{e}"
        );
        let d = Deployment::parse(
            r#"{ vars: { r: "never" }, monitor: [], hosts: { a: [ { name: "x", run: ["x"], restart: "{r}" } ] } }"#,
            "d.json5",
        )
        .unwrap();
        let (_, procs) = d.resolve(&[], &["r=on-failure".into()]).unwrap();
        assert_eq!(procs[0].restart_policy(), Restart::OnFailure);
        let e = d
            .resolve(&[], &["r=sometimes".into()])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("hosts.a.x") && e.contains("\"sometimes\""),
            "{e}"
        );
    }

    #[test]
    fn the_back_off_doubles_to_its_cap_and_resets_after_a_long_run() {
        let mut b = Backoff::default();
        let quick = Duration::from_secs(1);
        let delays: Vec<f64> = (0..7).map(|_| b.next(quick).as_secs_f64()).collect();
        assert_eq!(delays, [0.5, 1.0, 2.0, 4.0, 8.0, 10.0, 10.0]);
        assert_eq!(b.next(Duration::from_secs(30)), Duration::from_millis(500));
        assert_eq!(b.next(quick), Duration::from_secs(1));
    }

    #[test]
    fn substitution_syntax() {
        let vars: BTreeMap<String, String> = [("a".to_owned(), "1".to_owned())].into();
        assert_eq!(substitute("x{a}y{{z}}", &vars).unwrap(), "x1y{z}");
        assert!(substitute("{a", &vars).is_err());
        assert!(substitute("a}", &vars).is_err());
        assert!(substitute("{b}", &vars).unwrap_err().contains("{b}"));
    }
}
