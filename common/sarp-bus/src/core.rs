//! What the services' cores share with their adapters.
//!
//! A service's decisions about messages live in a core (`policy::core`, `sim_robot::core`, ...):
//! a plain struct that takes the time and one event and returns what to do. No clock, no
//! channel, no async inside, so a core runs the same under the bus and under a simulated
//! network. Besides its own messages, a core hands its adapter [`Note`]s (a counter, a
//! rejection, a log line), which [`Note::record`] turns into the service's counters and log.
//! The adapter reads the time from a [`Clock`] and hands it in; timers are deadlines on that
//! same time line.

use crate::service::Counters;
use sarp_wire::Rejection;
use std::time::Duration;

/// The time a core is given: how long since its adapter started. Monotonic; a simulated
/// network hands in its virtual time instead.
pub type Now = Duration;

/// A core's account of what it did, for the service's counters and log.
#[derive(Debug, Clone, PartialEq)]
pub enum Note {
    /// Add `by` to the status extra `name` (e.g. `commands_resent`).
    Count { name: &'static str, by: f64 },
    /// A message refused by what only the core knows; counted by its reason
    /// ([`Counters::reject`]).
    Reject { key: String, why: Rejection },
    /// A line of the service's log.
    Log { level: Level, message: String },
}

/// The level of a [`Note::Log`] line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    Debug,
    Info,
    Warn,
    Error,
}

impl Note {
    /// One more of the status extra `name`.
    pub fn count(name: &'static str) -> Self {
        Note::Count { name, by: 1.0 }
    }
    pub fn info(message: impl Into<String>) -> Self {
        Self::log(Level::Info, message)
    }
    pub fn warn(message: impl Into<String>) -> Self {
        Self::log(Level::Warn, message)
    }
    pub fn error(message: impl Into<String>) -> Self {
        Self::log(Level::Error, message)
    }
    pub fn log(level: Level, message: impl Into<String>) -> Self {
        Note::Log {
            level,
            message: message.into(),
        }
    }
    pub fn reject(key: impl Into<String>, why: Rejection) -> Self {
        Note::Reject {
            key: key.into(),
            why,
        }
    }

    /// Counts or logs the note: what the adapter does with every note its core returns.
    pub fn record(&self, counters: &Counters) {
        match self {
            Note::Count { name, by } => counters.add_extra(name, *by),
            Note::Reject { key, why } => counters.reject(key, why),
            Note::Log { level, message } => match level {
                Level::Debug => tracing::debug!("{message}"),
                Level::Info => tracing::info!("{message}"),
                Level::Warn => tracing::warn!("{message}"),
                Level::Error => tracing::error!("{message}"),
            },
        }
    }
}

/// The adapter's clock: [`Now`] from a tokio instant taken at its start, and back, for
/// sleeping until a core's deadline.
#[derive(Debug, Clone, Copy)]
pub struct Clock {
    start: tokio::time::Instant,
}

impl Default for Clock {
    fn default() -> Self {
        Self::start()
    }
}

impl Clock {
    /// A clock whose [`Now`] is zero at this moment.
    pub fn start() -> Self {
        Self {
            start: tokio::time::Instant::now(),
        }
    }
    /// The time since the clock started.
    pub fn now(&self) -> Now {
        self.start.elapsed()
    }
    /// The tokio instant of a core's deadline, to sleep until.
    pub fn instant(&self, at: Now) -> tokio::time::Instant {
        self.start + at
    }
    /// Sleeps until `at`, or forever when there is no deadline (a `select!` arm that never
    /// fires).
    pub async fn sleep_until(&self, at: Option<Now>) {
        match at {
            Some(at) => tokio::time::sleep_until(self.instant(at)).await,
            None => std::future::pending().await,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn notes_count_and_reject_into_the_counters() {
        let c = Counters::default();
        Note::count("commands_resent").record(&c);
        Note::Count {
            name: "commands_resent",
            by: 2.0,
        }
        .record(&c);
        Note::reject(
            "sarp/f/robot/r1/command",
            Rejection::UnknownTask("t9".into()),
        )
        .record(&c);
        Note::warn("a line").record(&c);
        let s = c.status("policy", "p", 0.0);
        let extra: std::collections::BTreeMap<_, _> = s.extra.into_iter().collect();
        assert_eq!(extra.get("commands_resent"), Some(&3.0));
        assert_eq!(s.rejected, 1);
        assert_eq!(extra.get("rejected.unknown_task"), Some(&1.0));
    }
}
