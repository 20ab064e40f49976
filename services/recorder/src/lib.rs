//! The recorder service: writes every message on the bus to an MCAP file.
//!
//! A thin adapter: Zenoh callbacks push each sample, as received, into an unbounded channel;
//! one thread owns the [`sarp_mcap::RecordingWriter`] and drains it. Nothing is dropped: the
//! channel grows instead, and the counts of received and written messages are reported at the
//! end. The embedded mode (`sarp search`) runs this same function inside its process.

use sarp_mcap::{Incoming, RecordingWriter};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{mpsc, Arc};
use zenoh::sample::SampleKind;
use zenoh::Session;

/// What the recorder did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RecorderStats {
    pub received: u64,
    pub written: u64,
    pub write_errors: u64,
}

#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    #[error("cannot create {path}: {message}")]
    Create { path: PathBuf, message: String },
    #[error("subscribing to {key}: {message}")]
    Subscribe { key: String, message: String },
    #[error("finishing {path}: {message}")]
    Finish { path: PathBuf, message: String },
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

/// Options of one recording.
#[derive(Debug, Clone)]
pub struct RecorderOptions {
    pub out: PathBuf,
    /// Key expressions to record (data and liveliness). Default: `sarp/**`.
    pub keys: Vec<String>,
    pub chunk_size: u64,
}

impl RecorderOptions {
    pub fn new(out: impl Into<PathBuf>) -> Self {
        Self {
            out: out.into(),
            keys: vec!["sarp/**".into()],
            chunk_size: sarp_mcap::writer::DEFAULT_CHUNK_SIZE,
        }
    }
}

/// A running recording. Dropping it without [`Recorder::finish`] still finishes the file on the
/// writer thread, but the caller learns nothing of errors.
pub struct Recorder {
    tx: Option<mpsc::Sender<Incoming>>,
    received: Arc<AtomicU64>,
    written: Arc<AtomicU64>,
    subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    writer: Option<std::thread::JoinHandle<Result<(u64, u64), String>>>,
    out: PathBuf,
}

fn create(path: &Path, chunk_size: u64) -> Result<RecordingWriter<BufWriter<File>>, RecorderError> {
    let err = |message: String| RecorderError::Create {
        path: path.to_owned(),
        message,
    };
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| err(e.to_string()))?;
    }
    let file = File::create(path).map_err(|e| err(e.to_string()))?;
    RecordingWriter::with_chunk_size(BufWriter::new(file), chunk_size)
        .map_err(|e| err(e.to_string()))
}

impl Recorder {
    /// Starts recording on `session`. Returns once every subscriber is declared.
    pub async fn start(
        session: &Session,
        options: &RecorderOptions,
    ) -> Result<Self, RecorderError> {
        let mut writer = create(&options.out, options.chunk_size)?;
        let (tx, rx) = mpsc::channel::<Incoming>();
        let out = options.out.clone();
        let written = Arc::new(AtomicU64::new(0));
        let written_by_thread = written.clone();
        let handle = std::thread::Builder::new()
            .name("mcap-writer".into())
            .spawn(move || {
                let mut errors = 0u64;
                for msg in rx {
                    match writer.write(&msg) {
                        Ok(()) => {
                            written_by_thread.fetch_add(1, Ordering::Relaxed);
                        }
                        Err(e) => {
                            errors += 1;
                            tracing::error!(key = %msg.key, error = %e, "cannot write message");
                        }
                    }
                }
                let written = writer.written();
                writer
                    .finish()
                    .map_err(|e| e.to_string())
                    .map(|_| (written, errors))
            })
            .map_err(|e| RecorderError::Create {
                path: out.clone(),
                message: format!("cannot start the writer thread: {e}"),
            })?;
        let received = Arc::new(AtomicU64::new(0));
        let mut subscribers = Vec::new();
        for key in &options.keys {
            let (tx_data, n_data) = (tx.clone(), received.clone());
            let data = session
                .declare_subscriber(key.clone())
                .callback(move |sample| {
                    n_data.fetch_add(1, Ordering::Relaxed);
                    let msg = Incoming {
                        key: sample.key_expr().as_str().to_owned(),
                        zenoh_encoding: sample.encoding().to_string(),
                        payload: sample.payload().to_bytes().into_owned(),
                        log_time_ns: sarp_bus::now_ns(),
                    };
                    // The receiver lives until every sender is gone: cannot fail before finish.
                    let _ = tx_data.send(msg);
                })
                .await
                .map_err(|e| RecorderError::Subscribe {
                    key: key.clone(),
                    message: e.to_string(),
                })?;
            let (tx_live, n_live) = (tx.clone(), received.clone());
            let live = session
                .liveliness()
                .declare_subscriber(key.clone())
                .history(true)
                .callback(move |sample| {
                    n_live.fetch_add(1, Ordering::Relaxed);
                    let alive = sample.kind() == SampleKind::Put;
                    let _ = tx_live.send(Incoming::liveliness(
                        sample.key_expr().as_str(),
                        alive,
                        sarp_bus::now_ns(),
                    ));
                })
                .await
                .map_err(|e| RecorderError::Subscribe {
                    key: format!("liveliness {key}"),
                    message: e.to_string(),
                })?;
            subscribers.push(data);
            subscribers.push(live);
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
            let _ = s.undeclare().await;
        }
        self.tx.take();
        let handle = self.writer.take();
        let out = self.out.clone();
        let joined = tokio::task::spawn_blocking(move || handle.map(|h| h.join()))
            .await
            .map_err(|e| RecorderError::Finish {
                path: out.clone(),
                message: e.to_string(),
            })?;
        let (written, write_errors) = match joined {
            Some(Ok(Ok(counts))) => counts,
            Some(Ok(Err(message))) => return Err(RecorderError::Finish { path: out, message }),
            Some(Err(_)) => {
                return Err(RecorderError::Finish {
                    path: out,
                    message: "the writer thread panicked".into(),
                })
            }
            None => (0, 0),
        };
        let stats = RecorderStats {
            received: self.received(),
            written,
            write_errors,
        };
        if stats.received != stats.written {
            tracing::error!(?stats, "received and written counts differ");
        } else {
            tracing::info!(?stats, out = %self.out.display(), "recording finished");
        }
        Ok(stats)
    }
}
