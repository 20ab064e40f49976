//! The recorder's bookkeeping, without I/O: which of the keys asked for are subscribed, which
//! file a recording goes to, the names of the encodings its channels are made of, when the
//! open chunk is flushed, and what was written and what failed.
//!
//! [`RecorderCore`] takes the outcome of each write and flush with the time ([`Now`], since
//! the writer thread started) and returns what to do ([`Output`]): flush the open chunk, log a
//! failure. It reads no clock: the flush is due by the time handed in, and its deadline is
//! [`RecorderCore::next_deadline`]. The MCAP writing itself (the channel of each key and
//! encoding, the schemas, the chunks) is `sarp_mcap::RecordingWriter`'s; the writer thread
//! (`crate::writer`) is the adapter between the two.

use crate::{IfExists, RecorderError};
use sarp_bus::core::{Note, Now};
use std::error::Error;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// What the core asks the writer thread to do, in this order.
#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    /// Close the open chunk and flush the file, and hand the outcome to
    /// [`RecorderCore::on_flushed`].
    Flush,
    /// A line of the log (a write or flush that failed).
    Note(Note),
}

/// The counts and the flush timing of one recording.
#[derive(Debug, Clone)]
pub struct RecorderCore {
    /// Flush at least this often; zero: only when a chunk is full.
    flush_interval: Duration,
    /// When the open chunk got its first message since the last flush.
    dirty_since: Option<Now>,
    written: u64,
    errors: u64,
}

impl RecorderCore {
    pub fn new(flush_interval: Duration) -> Self {
        Self {
            flush_interval,
            dirty_since: None,
            written: 0,
            errors: 0,
        }
    }

    /// Raw messages written.
    pub fn written(&self) -> u64 {
        self.written
    }

    /// Writes and flushes that failed.
    pub fn errors(&self) -> u64 {
        self.errors
    }

    /// When the open chunk is due to be flushed ([`RecorderCore::on_timer`]): a flush
    /// interval after its first message; none while nothing waits, or with no interval.
    pub fn next_deadline(&self) -> Option<Now> {
        if self.flush_interval.is_zero() {
            return None;
        }
        self.dirty_since.map(|t| t + self.flush_interval)
    }

    /// A message was written (or not: `result` says why) on `key`; a flush, if that made one
    /// due.
    pub fn on_written(
        &mut self,
        now: Now,
        key: &str,
        result: Result<(), &dyn Error>,
    ) -> Vec<Output> {
        let mut out = Vec::new();
        match result {
            Ok(()) => {
                self.written += 1;
                self.dirty_since.get_or_insert(now);
            }
            Err(e) => {
                self.errors += 1;
                out.push(Output::Note(Note::error(format!(
                    "cannot write message on {key}: {e}"
                ))));
            }
        }
        out.extend(self.on_timer(now));
        out
    }

    /// The flush, if it is due by `now`.
    pub fn on_timer(&mut self, now: Now) -> Vec<Output> {
        match self.next_deadline() {
            Some(at) if at <= now => {
                self.dirty_since = None;
                vec![Output::Flush]
            }
            _ => Vec::new(),
        }
    }

    /// The outcome of an [`Output::Flush`]. One that failed is counted and logged, and not
    /// tried again before the next message: the file is written as before.
    pub fn on_flushed(&mut self, _now: Now, result: Result<(), &dyn Error>) -> Vec<Output> {
        match result {
            Ok(()) => Vec::new(),
            Err(e) => {
                self.errors += 1;
                let line = format!("cannot flush the recording: {e}");
                vec![Output::Note(Note::error(line))]
            }
        }
    }
}

/// The names of the encodings a recording has seen: a fleet uses a few dozen, so each is
/// turned into its string once, not once per message (the writer makes a channel per key and
/// encoding name).
#[derive(Debug, Clone)]
pub struct EncodingNames<E>(Vec<(E, String)>);

impl<E> Default for EncodingNames<E> {
    fn default() -> Self {
        Self(Vec::new())
    }
}

impl<E: PartialEq + Clone + ToString> EncodingNames<E> {
    /// The name of `e`, made the first time `e` comes.
    pub fn name(&mut self, e: &E) -> &str {
        let i = match self.0.iter().position(|(k, _)| k == e) {
            Some(i) => i,
            None => {
                self.0.push((e.clone(), e.to_string()));
                self.0.len() - 1
            }
        };
        &self.0[i].1
    }

    /// How many encodings were named.
    pub fn len(&self) -> usize {
        self.0.len()
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

/// Which of `keys` to subscribe to: those no other one covers (`includes(a, b)`: every key of
/// `b` is one of `a`), so that `sarp/f/**` and `sarp/f/**/alive` together do not record every
/// liveliness change twice. Of equal keys the first stays. Indices into `keys`, in order.
pub fn uncovered<K>(keys: &[K], includes: impl Fn(&K, &K) -> bool) -> Vec<usize> {
    (0..keys.len())
        .filter(|&i| {
            let k = &keys[i];
            !keys
                .iter()
                .enumerate()
                .any(|(j, o)| j != i && includes(o, k) && (!includes(k, o) || j < i))
        })
        .collect()
}

/// The file a recording of `out` goes to under `policy`, given which paths are `taken`; an
/// error when `Fail` finds it taken. `Number` takes the first free `<stem>.<n>.<ext>` beside
/// it.
pub fn free_path(
    out: &Path,
    policy: IfExists,
    taken: impl Fn(&Path) -> bool,
) -> Result<PathBuf, RecorderError> {
    if !taken(out) || policy == IfExists::Overwrite {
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
        .find(|p| !taken(p))
        .ok_or_else(|| RecorderError::Exists {
            path: out.to_owned(),
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    const SECOND: Duration = Duration::from_secs(1);

    fn ms(ms: u64) -> Now {
        Duration::from_millis(ms)
    }

    fn failed() -> std::io::Error {
        std::io::Error::other("disk full")
    }

    #[test]
    fn the_open_chunk_is_flushed_a_flush_interval_after_its_first_message() {
        let mut c = RecorderCore::new(SECOND);
        assert_eq!(c.next_deadline(), None, "nothing waits");
        assert!(c.on_written(ms(100), "sarp/f/a", Ok(())).is_empty());
        assert_eq!(c.next_deadline(), Some(ms(1_100)));
        // More messages do not put it off.
        assert!(c.on_written(ms(900), "sarp/f/a", Ok(())).is_empty());
        assert_eq!(c.next_deadline(), Some(ms(1_100)));
        assert!(c.on_timer(ms(1_099)).is_empty(), "not yet due");
        assert_eq!(c.on_timer(ms(1_100)), [Output::Flush]);
        assert_eq!(c.next_deadline(), None, "flushed: nothing waits");
        assert!(c.on_timer(ms(5_000)).is_empty(), "nothing to flush");
        // A message when a flush is due flushes at once.
        c.on_written(ms(6_000), "sarp/f/a", Ok(()));
        assert_eq!(c.on_written(ms(7_000), "sarp/f/b", Ok(())), [Output::Flush]);
        assert_eq!(c.written(), 4);
        assert_eq!(c.errors(), 0);
    }

    #[test]
    fn with_no_flush_interval_only_a_full_chunk_is_flushed() {
        let mut c = RecorderCore::new(Duration::ZERO);
        for t in 0..10 {
            assert!(c.on_written(ms(t * 10_000), "sarp/f/a", Ok(())).is_empty());
        }
        assert_eq!(c.next_deadline(), None);
        assert!(c.on_timer(ms(1_000_000)).is_empty());
        assert_eq!(c.written(), 10);
    }

    #[test]
    fn failed_writes_and_flushes_are_counted_and_logged() {
        let mut c = RecorderCore::new(SECOND);
        let e = failed();
        let out = c.on_written(ms(0), "sarp/f/a", Err(&e));
        assert_eq!(
            out,
            [Output::Note(Note::error(
                "cannot write message on sarp/f/a: disk full"
            ))]
        );
        assert_eq!(c.next_deadline(), None, "nothing written waits");
        c.on_written(ms(10), "sarp/f/a", Ok(()));
        assert_eq!(c.on_timer(ms(1_010)), [Output::Flush]);
        let out = c.on_flushed(ms(1_010), Err(&e));
        assert_eq!(
            out,
            [Output::Note(Note::error(
                "cannot flush the recording: disk full"
            ))]
        );
        assert!(c.on_flushed(ms(1_011), Ok(())).is_empty());
        assert_eq!((c.written(), c.errors()), (1, 2));
        assert_eq!(c.next_deadline(), None, "not tried again before a message");
    }

    #[test]
    fn a_new_encoding_is_named_once() {
        #[derive(Clone, PartialEq)]
        struct Counted(&'static str, std::rc::Rc<std::cell::Cell<u32>>);
        impl std::fmt::Display for Counted {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                self.1.set(self.1.get() + 1);
                f.write_str(self.0)
            }
        }
        let made = std::rc::Rc::new(std::cell::Cell::new(0));
        let bincode = Counted("application/octet-stream;sarp.Status", made.clone());
        let json = Counted("application/json", made.clone());
        let mut names = EncodingNames::default();
        assert!(names.is_empty());
        for _ in 0..3 {
            assert_eq!(names.name(&bincode), bincode.0);
            assert_eq!(names.name(&json), json.0);
        }
        assert_eq!((names.len(), made.get()), (2, 2), "each named once");
    }

    #[test]
    fn keys_another_covers_are_left_out() {
        // A toy inclusion: `a/**` covers everything under `a/`.
        let includes = |a: &&str, b: &&str| match a.strip_suffix("**") {
            Some(prefix) => b.starts_with(prefix),
            None => a == b,
        };
        let keys = [
            "sarp/f/**",
            "sarp/f/**/alive",
            "sarp/g/x",
            "sarp/f/**",
            "sarp/g/x",
        ];
        assert_eq!(uncovered(&keys, includes), [0, 2]);
        assert!(uncovered::<&str>(&[], includes).is_empty());
    }

    #[test]
    fn a_taken_file_is_numbered_replaced_or_refused() {
        let taken = |p: &Path| {
            ["r/demo.mcap", "r/demo.1.mcap", "r/noext"]
                .iter()
                .any(|t| p == Path::new(t))
        };
        let out = Path::new("r/demo.mcap");
        let to = |policy| free_path(out, policy, taken).map_err(|e| e.to_string());
        assert_eq!(to(IfExists::Number), Ok(PathBuf::from("r/demo.2.mcap")));
        assert_eq!(to(IfExists::Overwrite), Ok(out.to_owned()));
        assert!(to(IfExists::Fail).unwrap_err().contains("demo.mcap exists"));
        let free = Path::new("r/new.mcap");
        assert_eq!(free_path(free, IfExists::Fail, taken).unwrap(), free);
        let bare = free_path(Path::new("r/noext"), IfExists::Number, taken).unwrap();
        assert_eq!(bare, Path::new("r/noext.1"));
    }
}
