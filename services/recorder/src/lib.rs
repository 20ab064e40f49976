//! The recorder service: writes every message on the bus to an MCAP file.
//!
//! The bookkeeping is a sans-I/O core's ([`core`]): which of the keys asked for are subscribed
//! (none another covers), which file a recording goes to, the encodings' names, when the open
//! chunk is flushed (by the time handed in), and the counts of what was written and what
//! failed. This file and `writer` are its adapter: Zenoh callbacks stamp each sample and
//! liveliness change with the wall clock and push it, as received, into an unbounded channel;
//! one thread owns the [`sarp_mcap::RecordingWriter`], drains the channel, writes each message
//! and does what the core says about flushing. Nothing is dropped: the channel grows instead,
//! and the counts of received and written messages are reported at the end. The embedded mode
//! (`sarp search`) runs this same function inside its process. [`replay`] is the way back: a
//! recording published onto the bus again.

pub mod core;
mod error;
pub mod foxglove;
pub mod replay;
mod settings;
mod writer;

pub use error::RecorderError;
pub use settings::{FoxgloveOptions, IfExists, RecorderOptions, DEFAULT_FLUSH_INTERVAL};

use crate::writer::{Queued, QueuedSample, Writing};
use sarp_bus::{Bus, CallbackSubscriber, KeyExpr};
use sarp_mcap::Incoming;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{mpsc, Arc};

/// The keys without those another key already covers ([`core::uncovered`], by Zenoh's
/// inclusion of key expressions).
fn cover(keys: &[String]) -> Result<Vec<String>, RecorderError> {
    let parsed = keys
        .iter()
        .map(|k| {
            KeyExpr::parse(k).map_err(|source| RecorderError::NotAKeyExpression {
                key: k.clone(),
                source,
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    let kept = core::uncovered(&parsed, |a, b| a.includes(b));
    Ok(kept.into_iter().map(|i| parsed[i].to_string()).collect())
}

/// The file a recording of `out` goes to under `policy` ([`core::free_path`]); an error when
/// `Fail` finds it taken.
pub fn recording_path(out: &Path, policy: IfExists) -> Result<PathBuf, RecorderError> {
    core::free_path(out, policy, Path::exists)
}

/// What the recorder did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RecorderStats {
    pub received: u64,
    /// Raw messages written: equal to `received` when nothing was lost.
    pub written: u64,
    pub write_errors: u64,
    /// Foxglove messages written besides them (`RecorderOptions::foxglove`).
    pub foxglove_written: u64,
    /// ROS 2 messages written besides them (`RecorderOptions::ros2`).
    pub ros2_written: u64,
}

/// Shared views of a running recorder's counters (for status messages).
#[derive(Debug, Clone)]
pub struct Counters {
    received: Arc<AtomicU64>,
    written: Arc<AtomicU64>,
}

impl Counters {
    pub fn received(&self) -> u64 {
        self.received.load(Ordering::Relaxed)
    }
    pub fn written(&self) -> u64 {
        self.written.load(Ordering::Relaxed)
    }
}

/// A running recording. Dropping it without [`Recorder::finish`] still finishes the file on the
/// writer thread, but the caller learns nothing of errors.
pub struct Recorder {
    tx: Option<mpsc::Sender<Queued>>,
    received: Arc<AtomicU64>,
    written: Arc<AtomicU64>,
    subscribers: Vec<CallbackSubscriber>,
    writer: Option<Writing>,
    out: PathBuf,
}

impl Recorder {
    /// Starts recording on `bus`. Returns once every subscriber is declared in its session:
    /// this return is the recorder's acknowledgement that it records from now on. Others learn
    /// of its subscriptions no later than of a liveliness token its host declares after this
    /// (the binary's and `sarp search`'s `service/recorder/<instance>/alive`).
    pub async fn start(bus: &Bus, options: &RecorderOptions) -> Result<Self, RecorderError> {
        let file = writer::open(options)?;
        let (tx, rx) = mpsc::channel::<Queued>();
        let written = Arc::new(AtomicU64::new(0));
        let handle = writer::spawn(file, options, rx, written.clone())?;
        let received = Arc::new(AtomicU64::new(0));
        let mut subscribers = Vec::new();
        for key in &cover(&options.keys)? {
            subscribers.push(subscribe_data(bus, key, tx.clone(), received.clone()).await?);
            subscribers.push(subscribe_liveliness(bus, key, tx.clone(), received.clone()).await?);
        }
        tracing::info!(out = %options.out.display(), keys = ?options.keys, "recording");
        Ok(Self {
            tx: Some(tx),
            received,
            written,
            subscribers,
            writer: Some(handle),
            out: options.out.clone(),
        })
    }

    /// Messages received so far.
    pub fn received(&self) -> u64 {
        self.received.load(Ordering::Relaxed)
    }

    pub fn counters(&self) -> Counters {
        Counters {
            received: self.received.clone(),
            written: self.written.clone(),
        }
    }

    /// Messages written so far (some may still sit in the open chunk, in memory).
    pub fn written(&self) -> u64 {
        self.written.load(Ordering::Relaxed)
    }

    /// Stops the subscribers, writes everything received, and finishes the file (summary and
    /// index).
    pub async fn finish(mut self) -> Result<RecorderStats, RecorderError> {
        for s in self.subscribers.drain(..) {
            s.undeclare().await;
        }
        self.tx.take();
        let handle = self.writer.take();
        let out = self.out.clone();
        // A join error of the blocking task is a panic: the closure only joins the thread.
        let joined = tokio::task::spawn_blocking(move || handle.map(|h| h.join()))
            .await
            .map_err(|_| RecorderError::WriterPanicked { path: out.clone() })?;
        let (written, write_errors, foxglove_written, ros2_written) = match joined {
            Some(Ok(Ok(counts))) => counts,
            Some(Ok(Err(source))) => return Err(RecorderError::Finish { path: out, source }),
            Some(Err(_)) => return Err(RecorderError::WriterPanicked { path: out }),
            None => (0, 0, 0, 0),
        };
        let stats = RecorderStats {
            received: self.received(),
            written,
            write_errors,
            foxglove_written,
            ros2_written,
        };
        if stats.received != stats.written {
            tracing::error!(?stats, "received and written counts differ");
        } else {
            tracing::info!(?stats, out = %self.out.display(), "recording finished");
        }
        Ok(stats)
    }
}

/// The samples on `key`, each counted and handed to the writer thread as it comes.
async fn subscribe_data(
    bus: &Bus,
    key: &str,
    tx: mpsc::Sender<Queued>,
    received: Arc<AtomicU64>,
) -> Result<CallbackSubscriber, RecorderError> {
    bus.subscribe_raw_with(key, move |sample| {
        received.fetch_add(1, Ordering::Relaxed);
        // On Zenoh's thread: only the stamp and a hand-over; the encoding is named and the
        // channel found on the writer thread.
        let msg = Queued::Sample(Box::new(QueuedSample {
            key: sample.key,
            encoding: sample.encoding,
            payload: sample.payload,
            log_time_ns: sarp_bus::now_ns(),
        }));
        // The receiver lives until every sender is gone: cannot fail before finish.
        let _ = tx.send(msg);
    })
    .await
    .map_err(|source| RecorderError::Subscribe {
        key: key.to_owned(),
        source,
    })
}

/// The liveliness changes on `key`, recorded as `@liveliness/<token>` messages.
async fn subscribe_liveliness(
    bus: &Bus,
    key: &str,
    tx: mpsc::Sender<Queued>,
    received: Arc<AtomicU64>,
) -> Result<CallbackSubscriber, RecorderError> {
    bus.subscribe_liveliness_with(key, true, move |change| {
        received.fetch_add(1, Ordering::Relaxed);
        let stamp = sarp_bus::now_ns();
        let _ = tx.send(Queued::Liveliness(Incoming::liveliness(
            &change.key,
            change.alive,
            stamp,
        )));
    })
    .await
    .map_err(|source| RecorderError::Subscribe {
        key: format!("liveliness {key}"),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::{cover, recording_path, IfExists};

    #[test]
    fn an_existing_recording_is_kept_unless_told_otherwise() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("demo.mcap");
        assert_eq!(recording_path(&out, IfExists::Number).unwrap(), out);
        std::fs::write(&out, b"first").unwrap();
        let second = recording_path(&out, IfExists::Number).unwrap();
        assert_eq!(second, dir.path().join("demo.1.mcap"));
        std::fs::write(&second, b"second").unwrap();
        assert_eq!(
            recording_path(&out, IfExists::Number).unwrap(),
            dir.path().join("demo.2.mcap")
        );
        assert_eq!(recording_path(&out, IfExists::Overwrite).unwrap(), out);
        let err = recording_path(&out, IfExists::Fail)
            .unwrap_err()
            .to_string();
        assert!(err.contains("demo.mcap exists"), "{err}");
        let bare = dir.path().join("noext");
        std::fs::write(&bare, b"x").unwrap();
        assert_eq!(
            recording_path(&bare, IfExists::Number).unwrap(),
            dir.path().join("noext.1")
        );
    }

    #[test]
    fn overlapping_keys_are_subscribed_once() {
        let keys = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        assert_eq!(
            cover(&keys(&["sarp/f/**", "sarp/f/**/alive", "sarp/f/**"])).unwrap(),
            keys(&["sarp/f/**"])
        );
        assert_eq!(
            cover(&keys(&["sarp/a/**", "sarp/b/x"])).unwrap(),
            keys(&["sarp/a/**", "sarp/b/x"])
        );
        let err = cover(&keys(&["sarp//x"])).unwrap_err().to_string();
        assert!(err.contains("sarp//x"), "{err}");
    }
}
