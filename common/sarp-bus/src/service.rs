//! What every SARP service shares, in one place: tracing to stderr, a shutdown signal
//! (SIGINT/SIGTERM or a trigger held by an embedding process), a liveliness token, counters of
//! what it received, rejected and published with per-sender sequence tracking, and the periodic
//! [`Status`] built from them. [`Counters::admit`] is the one gate every typed subscription's
//! messages go through: decode errors, content and key checks (`sarp_wire::validate`) and
//! stale sequence numbers are refused there and counted by reason (`rejected.<reason>`).
//!
//! A service's library entry takes a [`ServiceContext`]: the binary builds one from its
//! arguments and signals; `sarp search` builds one per embedded service (the base station's on
//! one shared session, `Bus::share`, each robot's and the monitor's on a session of its own),
//! so the same code runs both ways.

use crate::bus::{Bus, BusError, Received};
use sarp_wire::envelope::SeqVerdict;
use sarp_wire::validate::check_envelope;
use sarp_wire::{DecodeError, Rejection, SeqTracker, Status, Validate};
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::watch;

/// How often services publish their [`Status`] unless configured otherwise.
pub const DEFAULT_STATUS_PERIOD: Duration = Duration::from_secs(1);

/// Logs to stderr, filtered by `RUST_LOG` (default `info`). Safe to call twice (the second call
/// is ignored), so embedded services and tests may all call it.
pub fn init_tracing() {
    init_tracing_or("info");
}

/// [`init_tracing`] with another filter when `RUST_LOG` is not set: a test that runs services
/// in its own process wants their warnings, not their every step.
pub fn init_tracing_or(default_filter: &str) {
    let _ = tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| default_filter.into()),
        )
        .with_writer(std::io::stderr)
        .try_init();
}

/// A service's settings file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum SettingsError {
    #[error("cannot read service config {path}: {message}")]
    Read { path: String, message: String },
    #[error("service config {path}: line {line} column {column}: {message}")]
    Parse {
        path: String,
        line: usize,
        column: usize,
        message: String,
    },
}

/// Reads a service's `--service-config FILE` (JSON); `None` gives the defaults. Unknown fields
/// are errors in the settings types (`deny_unknown_fields`), so a typo is not silently ignored.
pub fn load_settings<T: serde::de::DeserializeOwned + Default>(
    path: Option<&Path>,
) -> Result<T, SettingsError> {
    let Some(path) = path else {
        return Ok(T::default());
    };
    let shown = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| SettingsError::Read {
        path: shown.clone(),
        message: e.to_string(),
    })?;
    serde_json::from_str(&text).map_err(|e| SettingsError::Parse {
        path: shown,
        line: e.line(),
        column: e.column(),
        message: e.to_string(),
    })
}

/// The receiving half of a shutdown: cheap to clone, every task of a service holds one.
#[derive(Debug, Clone)]
pub struct Shutdown(watch::Receiver<bool>);

/// The sending half: [`ShutdownTrigger::trigger`] stops every service holding the paired
/// [`Shutdown`].
#[derive(Debug, Clone)]
pub struct ShutdownTrigger(Arc<watch::Sender<bool>>);

impl Shutdown {
    pub fn new() -> (ShutdownTrigger, Shutdown) {
        let (tx, rx) = watch::channel(false);
        (ShutdownTrigger(Arc::new(tx)), Shutdown(rx))
    }

    /// A shutdown that fires on SIGINT or SIGTERM (what a service binary uses).
    pub fn on_signals() -> Shutdown {
        let (trigger, shutdown) = Shutdown::new();
        tokio::spawn(async move {
            wait_for_signal().await;
            tracing::info!("signal received, shutting down");
            trigger.trigger();
        });
        shutdown
    }

    pub fn is_triggered(&self) -> bool {
        *self.0.borrow()
    }

    /// Resolves once the shutdown is triggered (or its trigger is dropped).
    pub async fn wait(&self) {
        let mut rx = self.0.clone();
        let _ = rx.wait_for(|v| *v).await;
    }
}

impl ShutdownTrigger {
    pub fn trigger(&self) {
        let _ = self.0.send(true);
    }
}

#[cfg(unix)]
async fn wait_for_signal() {
    use tokio::signal::unix::{signal, SignalKind};
    match signal(SignalKind::terminate()) {
        Ok(mut term) => {
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {}
                _ = term.recv() => {}
            }
        }
        Err(_) => {
            let _ = tokio::signal::ctrl_c().await;
        }
    }
}

#[cfg(not(unix))]
async fn wait_for_signal() {
    let _ = tokio::signal::ctrl_c().await;
}

/// A service's counters. Shared by its tasks; the status loop reads them.
#[derive(Debug, Default)]
pub struct Counters {
    received: AtomicU64,
    rejected: AtomicU64,
    published: AtomicU64,
    seq: Mutex<SeqTracker>,
    extra: Mutex<BTreeMap<String, f64>>,
}

impl Counters {
    /// Counts a received envelope and checks its sequence number against its sender's
    /// (`SeqTracker`'s rule: a verdict that is not [`SeqVerdict::is_fresh`] is a stale message).
    pub fn received_envelope(
        &self,
        sender: &str,
        key: &str,
        seq: u64,
        stamp_ns: u64,
    ) -> SeqVerdict {
        self.received.fetch_add(1, Ordering::Relaxed);
        // Sequence numbers count per (sender, key): a sender numbers each key on its own.
        let id = format!("{sender}@{key}");
        let verdict = self
            .seq
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .observe_stamped(&id, seq, stamp_ns);
        match verdict {
            SeqVerdict::Gap { missing } => {
                tracing::warn!(sender, key, seq, missing, "sequence gap")
            }
            SeqVerdict::Restart => {
                tracing::info!(sender, key, seq, "sender restarted its numbering")
            }
            SeqVerdict::Duplicate { .. } | SeqVerdict::InOrder => {}
        }
        verdict
    }
    /// Counts a received message without an envelope (foreign input).
    pub fn received_raw(&self) {
        self.received.fetch_add(1, Ordering::Relaxed);
    }
    pub fn rejected(&self) {
        self.rejected.fetch_add(1, Ordering::Relaxed);
    }
    /// Counts a rejection and its reason: the status's `rejected` and its extra figure
    /// `rejected.<reason>` (e.g. `rejected.schema_version`). Returns how many of that reason
    /// there have been.
    pub fn rejected_for(&self, reason: &str) -> u64 {
        self.rejected();
        let mut extra = self.extra.lock().unwrap_or_else(|p| p.into_inner());
        let n = extra.entry(format!("rejected.{reason}")).or_insert(0.0);
        *n += 1.0;
        *n as u64
    }
    /// Counts a rejection by its [`Reason`] and logs it: at warn for the 1st, 2nd, 4th, 8th ...
    /// of a reason, else at debug, so that a flood of garbage cannot flood the log (no clock:
    /// the same input gives the same log).
    pub fn reject(&self, key: &str, why: &Rejection) {
        let reason = why.reason();
        let n = self.rejected_for(reason.as_str());
        if n.is_power_of_two() {
            tracing::warn!(key, %reason, count = n, "rejected: {why}");
        } else {
            tracing::debug!(key, %reason, count = n, "rejected: {why}");
        }
    }
    /// The one gate of a typed subscription's messages: counts each as received and returns it
    /// if it decoded, passed [`check_envelope`] (content, key), passed the service's own
    /// `check` (what needs its state, e.g. a robot not in the task) and is not stale by its
    /// sequence number; otherwise counts and logs the rejection with its reason
    /// ([`Counters::reject`]) and returns `None`. The sequence record moves only for messages
    /// that passed the content and key checks, so a message that cannot be true cannot lock
    /// its sender out; one refused only by the service's state
    /// ([`sarp_wire::validate::Reason::counts_in_sequence`]: a command of a task that just
    /// ended) moves it, so that
    /// the next one is not counted as a gap.
    pub fn admit_with<B: Validate>(
        &self,
        msg: Result<Received<B>, DecodeError>,
        check: impl FnOnce(&Received<B>) -> Result<(), Rejection>,
    ) -> Option<Received<B>> {
        let r = match msg {
            Ok(r) => r,
            Err(e) => {
                self.received_raw();
                let key = e.key.clone();
                self.reject(&key, &Rejection::Decode(e));
                return None;
            }
        };
        let env = &r.envelope;
        if let Err(why) = check_envelope(&r.key, env).and_then(|()| check(&r)) {
            if why.reason().counts_in_sequence() {
                // Sound, and refused only by this service's state: received in its sequence.
                let _ = self.received_envelope(&env.sender, &r.key, env.seq, env.stamp_ns);
            } else {
                self.received_raw();
            }
            self.reject(&r.key, &why);
            return None;
        }
        match self.received_envelope(&env.sender, &r.key, env.seq, env.stamp_ns) {
            SeqVerdict::Duplicate { last } => {
                self.reject(&r.key, &Rejection::StaleSeq { seq: env.seq, last });
                None
            }
            _ => Some(r),
        }
    }
    /// [`Counters::admit_with`] with no check of the service's own.
    pub fn admit<B: Validate>(&self, msg: Result<Received<B>, DecodeError>) -> Option<Received<B>> {
        self.admit_with(msg, |_| Ok(()))
    }
    pub fn published(&self) {
        self.published.fetch_add(1, Ordering::Relaxed);
    }
    /// Sets a named extra figure of the status.
    /// Services set theirs on every message: a figure already there is updated without
    /// allocating its name again.
    pub fn set_extra(&self, name: &str, value: f64) {
        let mut extra = self.extra.lock().unwrap_or_else(|p| p.into_inner());
        match extra.get_mut(name) {
            Some(v) => *v = value,
            None => {
                extra.insert(name.to_owned(), value);
            }
        }
    }
    /// Adds to a named extra figure of the status.
    pub fn add_extra(&self, name: &str, value: f64) {
        let mut extra = self.extra.lock().unwrap_or_else(|p| p.into_inner());
        match extra.get_mut(name) {
            Some(v) => *v += value,
            None => {
                extra.insert(name.to_owned(), value);
            }
        }
    }

    /// The status at this moment.
    pub fn status(&self, service: &str, instance: &str, uptime_s: f64) -> Status {
        let seq = self.seq.lock().unwrap_or_else(|p| p.into_inner()).clone();
        let extra = self.extra.lock().unwrap_or_else(|p| p.into_inner()).clone();
        Status {
            service: service.to_owned(),
            instance: instance.to_owned(),
            uptime_s,
            received: self.received.load(Ordering::Relaxed),
            rejected: self.rejected.load(Ordering::Relaxed),
            published: self.published.load(Ordering::Relaxed),
            last_seq: seq.last_seq.into_iter().collect(),
            gaps: seq.gaps,
            duplicates: seq.duplicates,
            extra: extra.into_iter().collect(),
        }
    }
}

/// Everything a service's library entry needs from its host.
#[derive(Clone)]
pub struct ServiceContext {
    pub bus: Arc<Bus>,
    pub service: String,
    pub instance: String,
    pub counters: Arc<Counters>,
    pub shutdown: Shutdown,
    pub status_period: Duration,
    /// Where [`ServiceContext::announce`] puts the liveliness token and the status.
    alive_key: String,
    status_key: String,
}

impl ServiceContext {
    pub fn new(bus: Bus, service: &str, instance: &str, shutdown: Shutdown) -> Self {
        let keys = bus.keys();
        let alive_key = keys.service_alive(service, instance);
        let status_key = keys.status(service, instance);
        Self {
            alive_key,
            status_key,
            bus: Arc::new(bus),
            service: service.to_owned(),
            instance: instance.to_owned(),
            counters: Arc::new(Counters::default()),
            shutdown,
            status_period: DEFAULT_STATUS_PERIOD,
        }
    }

    /// The context of a robot's process (a simulated robot, a perception bridge): its
    /// liveliness token is the robot's own `robot/<id>/alive` and its status goes to
    /// `robot/<id>/status`, so that everything it writes stays under the prefix a router's
    /// access control confines it to.
    pub fn for_robot(bus: Bus, service: &str, robot: &str, shutdown: Shutdown) -> Self {
        let mut ctx = Self::new(bus, service, robot, shutdown);
        ctx.alive_key = ctx.bus.keys().robot_alive(robot);
        ctx.status_key = ctx.bus.keys().robot_status(robot);
        ctx
    }

    /// Declares the service's liveliness token and starts the status loop; both end when the
    /// returned guard is dropped or the shutdown fires. Call once at the start of `run`, after
    /// the service's subscriptions and queryables: whoever sees the token knows them.
    ///
    /// On shutdown the last status goes out before the token is undeclared, on the same
    /// links: whoever sees the token go has everything the status loop published.
    pub async fn announce(&self) -> Result<Presence, BusError> {
        let token = self.bus.declare_token(&self.alive_key).await?;
        Ok(self.status_loop(Some(token)))
    }

    /// The status loop alone, for a process that does not hold its liveliness token for its
    /// whole life (a ROS 2 robot's bridge: the robot's token follows the robot's pose stream).
    /// It ends as [`ServiceContext::announce`]'s does, with a last status on shutdown.
    pub fn report_status(&self) -> Presence {
        self.status_loop(None)
    }

    /// Publishes the status every `status_period` and once more on shutdown, then drops
    /// `token`.
    fn status_loop(&self, token: Option<crate::LivelinessToken>) -> Presence {
        let status_key = self.status_key.clone();
        let ctx = self.clone();
        let started = Instant::now();
        let task = tokio::spawn(async move {
            let mut tick = tokio::time::interval(ctx.status_period);
            loop {
                let last = tokio::select! {
                    _ = tick.tick() => false,
                    _ = ctx.shutdown.wait() => true,
                };
                let status = ctx.counters.status(
                    &ctx.service,
                    &ctx.instance,
                    started.elapsed().as_secs_f64(),
                );
                if let Err(e) = ctx.bus.put(&status_key, status).await {
                    tracing::warn!("cannot publish status: {}", crate::bus::ErrorChain(&e));
                }
                if last {
                    break;
                }
            }
            drop(token);
        });
        Presence {
            task: Some(task),
            shutdown: self.shutdown.clone(),
        }
    }

    /// The current status (what the status loop publishes next).
    pub fn status_now(&self, uptime_s: f64) -> Status {
        self.counters
            .status(&self.service, &self.instance, uptime_s)
    }
}

/// The liveliness token and status loop of a running service (the loop owns the token).
pub struct Presence {
    task: Option<tokio::task::JoinHandle<()>>,
    shutdown: Shutdown,
}

impl Presence {
    /// Ends the presence: after a shutdown, waits (up to [`crate::bus::CLOSE_TIMEOUT`]) for the
    /// last status and the token's undeclaration to go out; otherwise stops at once. A service
    /// calls it last, so that a binary does not exit before its last status has left.
    pub async fn close(mut self) {
        let Some(task) = self.task.take() else { return };
        if self.shutdown.is_triggered() {
            let _ = tokio::time::timeout(crate::bus::CLOSE_TIMEOUT, task).await;
        } else {
            task.abort();
        }
    }
}

impl Drop for Presence {
    /// On shutdown the status loop publishes a last status and ends by itself; dropped for
    /// any other reason (the service failed), it is stopped at once.
    fn drop(&mut self) {
        if let Some(task) = &self.task {
            if !self.shutdown.is_triggered() {
                task.abort();
            }
        }
    }
}

/// The command line every service binary shares: the Zenoh arguments, its settings file and its
/// instance name. Flattened into each binary's own arguments so the flags are the same everywhere.
#[derive(Debug, Clone, clap::Args)]
pub struct ServiceArgs {
    #[command(flatten)]
    pub zenoh: crate::ZenohArgs,
    /// The service's JSON settings (fields and defaults: the service's `*Settings` type); omitted
    /// fields take their defaults, unknown ones are errors.
    #[arg(long, value_name = "FILE")]
    pub service_config: Option<std::path::PathBuf>,
    /// This instance's name (status and liveliness keys).
    #[arg(long, default_value = "0")]
    pub instance: String,
}

impl ServiceArgs {
    /// The settings from `--service-config`, or the defaults.
    pub fn settings<T: serde::de::DeserializeOwned + Default>(&self) -> Result<T, SettingsError> {
        load_settings(self.service_config.as_deref())
    }

    /// Opens the service's session (see [`open_service`]).
    pub async fn open(&self, service: &str) -> Result<ServiceContext, BusError> {
        open_service(&self.zenoh, service, &self.instance).await
    }
}

/// The settings of a service that has none: its `--service-config` file must be `{}`.
#[derive(Debug, Clone, Default, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoSettings {}

/// Opens a service's session from the common arguments, with a shutdown on SIGINT/SIGTERM:
/// what each service binary does first.
pub async fn open_service(
    args: &crate::ZenohArgs,
    service: &str,
    instance: &str,
) -> Result<ServiceContext, BusError> {
    let bus = Bus::open(args, &format!("{service}.{instance}")).await?;
    Ok(ServiceContext::new(
        bus,
        service,
        instance,
        Shutdown::on_signals(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use sarp_wire::{Envelope, TaskEvent, TaskOutcome};

    fn event(seq: u64) -> Result<Received<TaskEvent>, DecodeError> {
        let body = TaskEvent::Ended(TaskOutcome {
            task_id: "t1".into(),
            reported_location: Some(1),
            total_cost: 1.0,
            steps: 1,
            reason: "reported".into(),
        });
        Ok(Received {
            key: "sarp/f/tasks".into(),
            envelope: Envelope::new("policy.0", seq, 1_000 + seq, body),
        })
    }

    #[test]
    fn a_message_refused_only_by_the_receivers_state_leaves_no_gap() {
        let c = Counters::default();
        assert!(c.admit(event(0)).is_some());
        // Refused because of what the receiver knows (a task it is not in): still received.
        let refused = c.admit_with(event(1), |_| Err(Rejection::UnknownTask("t1".into())));
        assert!(refused.is_none());
        assert!(c.admit(event(2)).is_some());
        let s = c.status("x", "0", 0.0);
        assert_eq!((s.gaps, s.duplicates), (0, 0), "{s:?}");
        assert_eq!((s.received, s.rejected), (3, 1), "{s:?}");
        // Refused as untrue content: its number does not count, so the next one shows a gap
        // (and a forged number cannot lock the sender out).
        let refused = c.admit_with(event(3), |_| Err(Rejection::invalid("body", "made up")));
        assert!(refused.is_none());
        assert!(c.admit(event(4)).is_some());
        assert_eq!(c.status("x", "0", 0.0).gaps, 1);
    }
}
