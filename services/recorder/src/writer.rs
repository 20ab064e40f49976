//! The writer thread: one thread owns the [`RecordingWriter`] and takes the messages Zenoh's
//! callbacks queue, writes each, and carries out what the core ([`RecorderCore`]) says about
//! flushing; between messages it sleeps until the core's deadline.

use crate::core::{EncodingNames, Output, RecorderCore};
use crate::{foxglove, RecorderError, RecorderOptions};
use sarp_bus::bus::ZEncoding;
use sarp_bus::core::{Level, Note, Now};
use sarp_mcap::{Incoming, McapError, RecordingWriter};
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::sync::Arc;
use std::time::Instant;

/// A message on its way from Zenoh's callback to the writer thread.
pub(crate) enum Queued {
    Sample(Box<QueuedSample>),
    Liveliness(Incoming),
}

pub(crate) struct QueuedSample {
    pub key: String,
    pub encoding: ZEncoding,
    pub payload: Vec<u8>,
    pub log_time_ns: u64,
}

impl Queued {
    fn key(&self) -> &str {
        match self {
            Queued::Sample(s) => &s.key,
            Queued::Liveliness(m) => &m.key,
        }
    }
}

/// What the writer thread reports: raw messages written, write errors, Foxglove messages,
/// ROS 2 messages.
pub(crate) type WriterCounts = (u64, u64, u64, u64);

/// The thread's end: its counts, or why the file could not be finished.
pub(crate) type Writing = std::thread::JoinHandle<Result<WriterCounts, McapError>>;

type Writer = RecordingWriter<BufWriter<File>>;

/// The recording's file, with the Foxglove and ROS 2 topics if asked for.
pub(crate) fn open(options: &RecorderOptions) -> Result<Writer, RecorderError> {
    let mut writer = create(&options.out, options.chunk_size)?;
    if let Some(f) = &options.foxglove {
        let maps = f.world.clone().map(foxglove::map_source);
        writer = writer.with_foxglove(sarp_mcap::foxglove::Converter::new(maps));
    }
    if let Some(f) = &options.ros2 {
        let maps = f.world.clone().map(foxglove::map_source);
        writer = writer.with_ros2(sarp_mcap::ros2::Ros2Converter::new(maps));
    }
    Ok(writer)
}

fn create(path: &Path, chunk_size: u64) -> Result<Writer, RecorderError> {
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

/// Starts the thread writing what comes on `rx` until every sender is gone; `written` follows
/// the core's count, for the recorder's status.
pub(crate) fn spawn(
    writer: Writer,
    options: &RecorderOptions,
    rx: Receiver<Queued>,
    written: Arc<AtomicU64>,
) -> Result<Writing, RecorderError> {
    let thread = WriterThread {
        writer,
        core: RecorderCore::new(options.flush_interval),
        encodings: EncodingNames::default(),
        written,
        start: Instant::now(),
    };
    std::thread::Builder::new()
        .name("mcap-writer".into())
        .spawn(move || thread.run(rx))
        .map_err(|source| RecorderError::Thread {
            path: options.out.clone(),
            source,
        })
}

struct WriterThread {
    writer: Writer,
    core: RecorderCore,
    encodings: EncodingNames<ZEncoding>,
    written: Arc<AtomicU64>,
    start: Instant,
}

impl WriterThread {
    fn now(&self) -> Now {
        self.start.elapsed()
    }

    fn run(mut self, rx: Receiver<Queued>) -> Result<WriterCounts, McapError> {
        loop {
            let out = match self.next(&rx) {
                Ok(msg) => self.write(&msg),
                Err(RecvTimeoutError::Timeout) => self.core.on_timer(self.now()),
                Err(RecvTimeoutError::Disconnected) => break,
            };
            self.apply(out);
        }
        let (written, foxglove, ros2) = (
            self.writer.written(),
            self.writer.foxglove_written(),
            self.writer.ros2_written(),
        );
        let errors = self.core.errors();
        self.writer
            .finish()
            .map(|_| (written, errors, foxglove, ros2))
    }

    /// The next message, waiting no longer than the core's deadline.
    fn next(&self, rx: &Receiver<Queued>) -> Result<Queued, RecvTimeoutError> {
        match self.core.next_deadline() {
            None => rx.recv().map_err(|_| RecvTimeoutError::Disconnected),
            Some(at) => rx.recv_timeout(at.saturating_sub(self.now())),
        }
    }

    fn write(&mut self, msg: &Queued) -> Vec<Output> {
        let result = match msg {
            Queued::Sample(s) => self.writer.write_parts(
                &s.key,
                self.encodings.name(&s.encoding),
                &s.payload,
                s.log_time_ns,
            ),
            Queued::Liveliness(m) => self.writer.write(m),
        };
        let out = self
            .core
            .on_written(self.now(), msg.key(), outcome(&result));
        self.written.store(self.core.written(), Ordering::Relaxed);
        out
    }

    fn apply(&mut self, outputs: Vec<Output>) {
        for output in outputs {
            match output {
                Output::Flush => {
                    let result = self.writer.flush();
                    let more = self.core.on_flushed(self.now(), outcome(&result));
                    self.apply(more);
                }
                Output::Note(note) => log(&note),
            }
        }
    }
}

/// A write's or flush's outcome, as the core takes it.
fn outcome(result: &Result<(), McapError>) -> Result<(), &dyn std::error::Error> {
    result
        .as_ref()
        .map_err(|e| e as &dyn std::error::Error)
        .copied()
}

/// A note of the core in the log: the recorder's counts are the core's own, so its notes are
/// log lines only.
fn log(note: &Note) {
    let Note::Log { level, message } = note else {
        return;
    };
    match level {
        Level::Debug => tracing::debug!("{message}"),
        Level::Info => tracing::info!("{message}"),
        Level::Warn => tracing::warn!("{message}"),
        Level::Error => tracing::error!("{message}"),
    }
}
