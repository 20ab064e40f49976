//! The recorder service: writes every message on the bus to an MCAP file.
//!
//! A thin adapter: Zenoh callbacks push each sample, as received, into an unbounded channel;
//! one thread owns the [`sarp_mcap::RecordingWriter`] and drains it. Nothing is dropped: the
//! channel grows instead, and the counts of received and written messages are reported at the
//! end. The embedded mode (`sarp search`) runs this same function inside its process.
//! [`replay`] is the way back: a recording published onto the bus again.

pub mod foxglove;
pub mod replay;

use sarp_bus::bus::ZEncoding;
use sarp_bus::{Bus, BusError, CallbackSubscriber};
use sarp_mcap::{Incoming, RecordingWriter};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{mpsc, Arc};

/// The keys without those another key already covers: `sarp/f/**` and `sarp/f/**/alive`
/// together would record every liveliness change twice.
fn cover(keys: &[String]) -> Result<Vec<String>, RecorderError> {
    let parsed = keys
        .iter()
        .map(|k| {
            zenoh::key_expr::KeyExpr::try_from(k.clone()).map_err(|source| {
                RecorderError::NotAKeyExpression {
                    key: k.clone(),
                    source,
                }
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    let mut out: Vec<String> = Vec::new();
    for (i, k) in parsed.iter().enumerate() {
        let covered = parsed
            .iter()
            .enumerate()
            .any(|(j, o)| j != i && o.includes(k) && (!k.includes(o) || j < i));
        if !covered {
            out.push(k.to_string());
        }
    }
    Ok(out)
}

/// What the recorder binary does when its `--out` file is already there.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum IfExists {
    /// Keep it and write the first free `<stem>.<n>.<ext>` beside it (`demo.mcap` ->
    /// `demo.1.mcap`): a recorder restarted after a crash never destroys what the one before
    /// it wrote.
    #[default]
    Number,
    /// Replace it.
    Overwrite,
    /// Refuse to start.
    Fail,
}

/// The file a recording of `out` goes to under `policy`; an error when `Fail` finds it taken.
pub fn recording_path(out: &Path, policy: IfExists) -> Result<PathBuf, RecorderError> {
    if !out.exists() || policy == IfExists::Overwrite {
        return Ok(out.to_owned());
    }
    if policy == IfExists::Fail {
        return Err(RecorderError::Exists {
            path: out.to_owned(),
        });
    }
    let stem = out
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let ext = out
        .extension()
        .map(|e| format!(".{}", e.to_string_lossy()))
        .unwrap_or_default();
    (1u32..)
        .map(|n| out.with_file_name(format!("{stem}.{n}{ext}")))
        .find(|p| !p.exists())
        .ok_or_else(|| RecorderError::Exists {
            path: out.to_owned(),
        })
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
}

#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    #[error("{path} exists (--if-exists number writes beside it, overwrite replaces it)")]
    Exists { path: PathBuf },
    #[error("cannot create {path}")]
    Create {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot start the recording {path}")]
    Start {
        path: PathBuf,
        #[source]
        source: sarp_mcap::McapError,
    },
    #[error("cannot start the writer thread of {path}")]
    Thread {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{key:?} is not a key expression")]
    NotAKeyExpression {
        key: String,
        #[source]
        source: zenoh::Error,
    },
    #[error("subscribing to {key}")]
    Subscribe {
        key: String,
        #[source]
        source: BusError,
    },
    #[error("finishing {path}")]
    Finish {
        path: PathBuf,
        #[source]
        source: sarp_mcap::McapError,
    },
    #[error("finishing {path}: the writer thread panicked")]
    WriterPanicked { path: PathBuf },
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

/// How often a recorder closes its open chunk by default.
pub const DEFAULT_FLUSH_INTERVAL: std::time::Duration = std::time::Duration::from_secs(1);

/// Options of one recording.
#[derive(Debug, Clone)]
pub struct RecorderOptions {
    pub out: PathBuf,
    /// Key expressions to record (data and liveliness). Default: `sarp/**`.
    pub keys: Vec<String>,
    pub chunk_size: u64,
    /// Close the open chunk at least this often (zero: only when it is full), so a killed
    /// recorder loses at most this much of a quiet fleet's traffic, not a whole chunk's worth.
    pub flush_interval: std::time::Duration,
    /// Also write the Foxglove topics (`sarp_mcap::foxglove`) next to the raw channels; with
    /// a world, `/map` too. The raw channels are the same either way.
    pub foxglove: Option<FoxgloveOptions>,
}

/// What the live Foxglove topics need beyond the messages.
#[derive(Clone, Default)]
pub struct FoxgloveOptions {
    /// The world the task's scene is drawn from (`/map`); none: no `/map`.
    pub world: Option<Arc<sarp_world::World>>,
}

impl std::fmt::Debug for FoxgloveOptions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FoxgloveOptions")
            .field("world", &self.world.is_some())
            .finish()
    }
}

impl RecorderOptions {
    pub fn new(out: impl Into<PathBuf>) -> Self {
        Self {
            out: out.into(),
            keys: vec!["sarp/**".into()],
            chunk_size: sarp_mcap::writer::DEFAULT_CHUNK_SIZE,
            flush_interval: DEFAULT_FLUSH_INTERVAL,
            foxglove: None,
        }
    }
}

/// A message on its way from Zenoh's callback to the writer thread.
enum Queued {
    Sample(Box<QueuedSample>),
    Liveliness(Incoming),
}

struct QueuedSample {
    key: String,
    encoding: ZEncoding,
    payload: Vec<u8>,
    log_time_ns: u64,
}

impl Queued {
    fn key(&self) -> &str {
        match self {
            Queued::Sample(s) => &s.key,
            Queued::Liveliness(m) => &m.key,
        }
    }
}

/// The writer thread's names of the Zenoh encodings it has seen: a fleet uses a few dozen, so
/// each is turned into its string once, not once per message.
#[derive(Default)]
struct EncodingNames(Vec<(ZEncoding, String)>);

impl EncodingNames {
    fn name(&mut self, e: &ZEncoding) -> &str {
        let i = match self.0.iter().position(|(k, _)| k == e) {
            Some(i) => i,
            None => {
                self.0.push((e.clone(), e.to_string()));
                self.0.len() - 1
            }
        };
        &self.0[i].1
    }
}

/// What the writer thread reports: raw messages written, write errors, Foxglove messages.
type WriterCounts = (u64, u64, u64);

/// A running recording. Dropping it without [`Recorder::finish`] still finishes the file on the
/// writer thread, but the caller learns nothing of errors.
pub struct Recorder {
    tx: Option<mpsc::Sender<Queued>>,
    received: Arc<AtomicU64>,
    written: Arc<AtomicU64>,
    subscribers: Vec<CallbackSubscriber>,
    writer: Option<std::thread::JoinHandle<Result<WriterCounts, sarp_mcap::McapError>>>,
    out: PathBuf,
}

fn create(path: &Path, chunk_size: u64) -> Result<RecordingWriter<BufWriter<File>>, RecorderError> {
    let io = |source| RecorderError::Create {
        path: path.to_owned(),
        source,
    };
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(io)?;
    }
    let file = File::create(path).map_err(io)?;
    RecordingWriter::with_chunk_size(BufWriter::new(file), chunk_size).map_err(|source| {
        RecorderError::Start {
            path: path.to_owned(),
            source,
        }
    })
}

impl Recorder {
    /// Starts recording on `bus`. Returns once every subscriber is declared in its session:
    /// this return is the recorder's acknowledgement that it records from now on. Others learn
    /// of its subscriptions no later than of a liveliness token its host declares after this
    /// (the binary's and `sarp search`'s `service/recorder/<instance>/alive`).
    pub async fn start(bus: &Bus, options: &RecorderOptions) -> Result<Self, RecorderError> {
        let mut writer = create(&options.out, options.chunk_size)?;
        if let Some(f) = &options.foxglove {
            let maps = f.world.clone().map(foxglove::map_source);
            writer = writer.with_foxglove(sarp_mcap::foxglove::Converter::new(maps));
        }
        let flush_interval = options.flush_interval;
        let (tx, rx) = mpsc::channel::<Queued>();
        let out = options.out.clone();
        let written = Arc::new(AtomicU64::new(0));
        let written_by_thread = written.clone();
        let handle = std::thread::Builder::new()
            .name("mcap-writer".into())
            .spawn(move || {
                let mut errors = 0u64;
                // When the open chunk got its first message since the last flush.
                let mut dirty_since: Option<std::time::Instant> = None;
                let wait = if flush_interval.is_zero() {
                    std::time::Duration::from_secs(3600)
                } else {
                    flush_interval
                };
                let mut encodings = EncodingNames::default();
                loop {
                    match rx.recv_timeout(wait) {
                        Ok(msg) => {
                            let result = match &msg {
                                Queued::Sample(s) => writer.write_parts(
                                    &s.key,
                                    encodings.name(&s.encoding),
                                    &s.payload,
                                    s.log_time_ns,
                                ),
                                Queued::Liveliness(m) => writer.write(m),
                            };
                            match result {
                                Ok(()) => {
                                    written_by_thread.fetch_add(1, Ordering::Relaxed);
                                    dirty_since.get_or_insert_with(std::time::Instant::now);
                                }
                                Err(e) => {
                                    errors += 1;
                                    tracing::error!(key = %msg.key(), error = %e, "cannot write message");
                                }
                            }
                        }
                        Err(mpsc::RecvTimeoutError::Timeout) => {}
                        Err(mpsc::RecvTimeoutError::Disconnected) => break,
                    }
                    if !flush_interval.is_zero()
                        && dirty_since.is_some_and(|t| t.elapsed() >= flush_interval)
                    {
                        if let Err(e) = writer.flush() {
                            errors += 1;
                            tracing::error!(error = %e, "cannot flush the recording");
                        }
                        dirty_since = None;
                    }
                }
                let written = writer.written();
                let foxglove = writer.foxglove_written();
                writer.finish().map(|_| (written, errors, foxglove))
            })
            .map_err(|source| RecorderError::Thread {
                path: out.clone(),
                source,
            })?;
        let received = Arc::new(AtomicU64::new(0));
        let mut subscribers = Vec::new();
        for key in &cover(&options.keys)? {
            let (tx_data, n_data) = (tx.clone(), received.clone());
            let data = bus
                .subscribe_raw_with(key, move |sample| {
                    n_data.fetch_add(1, Ordering::Relaxed);
                    // On Zenoh's thread: only the stamp and a hand-over; the encoding is
                    // named and the channel found on the writer thread.
                    let msg = Queued::Sample(Box::new(QueuedSample {
                        key: sample.key,
                        encoding: sample.encoding,
                        payload: sample.payload,
                        log_time_ns: sarp_bus::now_ns(),
                    }));
                    // The receiver lives until every sender is gone: cannot fail before finish.
                    let _ = tx_data.send(msg);
                })
                .await
                .map_err(|source| RecorderError::Subscribe {
                    key: key.clone(),
                    source,
                })?;
            let (tx_live, n_live) = (tx.clone(), received.clone());
            let live = bus
                .subscribe_liveliness_with(key, true, move |change| {
                    n_live.fetch_add(1, Ordering::Relaxed);
                    let _ = tx_live.send(Queued::Liveliness(Incoming::liveliness(
                        &change.key,
                        change.alive,
                        sarp_bus::now_ns(),
                    )));
                })
                .await
                .map_err(|source| RecorderError::Subscribe {
                    key: format!("liveliness {key}"),
                    source,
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
            s.undeclare().await;
        }
        self.tx.take();
        let handle = self.writer.take();
        let out = self.out.clone();
        // A join error of the blocking task is a panic: the closure only joins the thread.
        let joined = tokio::task::spawn_blocking(move || handle.map(|h| h.join()))
            .await
            .map_err(|_| RecorderError::WriterPanicked { path: out.clone() })?;
        let (written, write_errors, foxglove_written) = match joined {
            Some(Ok(Ok(counts))) => counts,
            Some(Ok(Err(source))) => return Err(RecorderError::Finish { path: out, source }),
            Some(Err(_)) => return Err(RecorderError::WriterPanicked { path: out }),
            None => (0, 0, 0),
        };
        let stats = RecorderStats {
            received: self.received(),
            written,
            write_errors,
            foxglove_written,
        };
        if stats.received != stats.written {
            tracing::error!(?stats, "received and written counts differ");
        } else {
            tracing::info!(?stats, out = %self.out.display(), "recording finished");
        }
        Ok(stats)
    }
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
