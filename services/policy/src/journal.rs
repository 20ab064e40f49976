//! The task journal (`policy --state-dir DIR`): what a restarted policy needs to pick its tasks
//! up again. One file per running task, `DIR/<task id>.task.jsonl`: a first line with the
//! task's spec (and the context prior it started from, if any), then one line per round the
//! agent stepped: the robots out of the task at that step, the observations and the `lambda`
//! it was given. A line is written (and flushed to the kernel) before the round's commands go
//! out, so every command a robot may hold is in the journal; the file is removed when the
//! task ends.
//!
//! Resuming is replaying: the agent is deterministic (`sarp_agent::Task::step` on the same
//! inputs gives the same belief and commands), so the restarted policy rebuilds the task's plan,
//! steps the agent through the journal's rounds and is where it was, then sends the last
//! round's commands again (a robot that already executed one answers with its observation
//! again). A torn last line (the process killed in the middle of a write) is not a round: it
//! is cut and reported. JSON lines, because the journal is small, read once, and a person may
//! want to read it.

use sarp_agent::{Coordination, FirstLook, RobotObservation, TurnOrder};
use sarp_wire::TaskSpec;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

/// The file name ending of a task's journal.
pub const SUFFIX: &str = ".task.jsonl";

/// The record of ended tasks in the state directory: one `TaskOutcome` per line, appended
/// before a task's journal is removed, so that a restarted policy still knows which tasks
/// ended (and how) and answers a repeated assignment of one with its end.
pub const ENDED: &str = "ended.jsonl";

#[derive(Debug, thiserror::Error)]
pub enum JournalError {
    #[error("task journal {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("task journal {path}, line {line}: {message}")]
    Bad {
        path: PathBuf,
        line: usize,
        message: String,
    },
}

/// The first line: the task, the context prior it started from (`sarp_prior`), and how its
/// rounds were decided, so that a resumed task steps them again as they were decided whatever
/// the restarted policy's settings say.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub spec: TaskSpec,
    pub prior: Option<Vec<f64>>,
    /// A journal written before the header held it has none: `sequential`, the only default
    /// there has been. A value no agent knows makes the header unreadable.
    #[serde(default)]
    pub coordination: Coordination,
    /// A journal written before the header held it has none: `skip`, how round 0 was decided
    /// then.
    #[serde(default = "skip")]
    pub first_look: FirstLook,
    /// A journal written before the header held it has none: `task`, the order of the turns
    /// then.
    #[serde(default = "task_order")]
    pub turn_order: TurnOrder,
}

fn skip() -> FirstLook {
    FirstLook::Skip
}

fn task_order() -> TurnOrder {
    TurnOrder::Task
}

/// One robot's observation as the agent took it (`sarp_agent::RobotObservation`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Looked {
    pub robot: usize,
    pub action: Option<usize>,
    pub waypoint: usize,
    pub detected: bool,
    pub cost: f64,
}

impl From<&RobotObservation> for Looked {
    fn from(o: &RobotObservation) -> Self {
        Self {
            robot: o.robot,
            action: o.action,
            waypoint: o.waypoint,
            detected: o.detected,
            cost: o.cost,
        }
    }
}

impl From<&Looked> for RobotObservation {
    fn from(o: &Looked) -> Self {
        Self {
            robot: o.robot,
            action: o.action,
            waypoint: o.waypoint,
            detected: o.detected,
            cost: o.cost,
        }
    }
}

/// One round the agent stepped: who was out of the task, what it saw, the bias it was given.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RoundRecord {
    pub inactive: Vec<usize>,
    pub observations: Vec<Looked>,
    pub lambda: Option<Vec<f64>>,
}

/// A journal read back: the task, its rounds, and how many bytes of a torn tail were cut.
#[derive(Debug, Clone, PartialEq)]
pub struct Resumed {
    pub header: Header,
    pub rounds: Vec<RoundRecord>,
    pub cut_bytes: u64,
}

/// The journal of one running task.
#[derive(Debug)]
pub struct Journal {
    path: PathBuf,
    file: std::fs::File,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> JournalError + '_ {
    move |source| JournalError::Io {
        path: path.to_owned(),
        source,
    }
}

/// A task id as a file name: anything but ASCII letters, digits, `-` and `_` is escaped.
fn file_name(task_id: &str) -> String {
    let mut s = String::new();
    for c in task_id.chars() {
        if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
            s.push(c);
        } else {
            s.push_str(&format!("%{:02x}", c as u32));
        }
    }
    s + SUFFIX
}

impl Journal {
    /// Starts the journal of a new task in `dir` (replacing one of the same id).
    pub fn create(dir: &Path, header: &Header) -> Result<Self, JournalError> {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let path = dir.join(file_name(&header.spec.task_id));
        let file = std::fs::File::create(&path).map_err(io(&path))?;
        let mut j = Self { path, file };
        j.append(header)?;
        Ok(j)
    }

    /// Goes on writing a journal read back by [`read`] (its torn tail already cut).
    pub fn reopen(path: &Path) -> Result<Self, JournalError> {
        let file = std::fs::OpenOptions::new()
            .append(true)
            .open(path)
            .map_err(io(path))?;
        Ok(Self {
            path: path.to_owned(),
            file,
        })
    }

    fn append(&mut self, value: &impl Serialize) -> Result<(), JournalError> {
        let mut line = serde_json::to_vec(value).map_err(|e| JournalError::Bad {
            path: self.path.clone(),
            line: 0,
            message: e.to_string(),
        })?;
        line.push(b'\n');
        // One write per line: a kill leaves a whole line or a torn last one, never a mix.
        self.file.write_all(&line).map_err(io(&self.path))
    }

    /// Records a round before its commands go out.
    pub fn round(&mut self, record: &RoundRecord) -> Result<(), JournalError> {
        self.append(record)
    }

    /// The task ended: its journal goes.
    pub fn finish(self) -> Result<(), JournalError> {
        drop(self.file);
        std::fs::remove_file(&self.path).map_err(io(&self.path))
    }
}

/// Appends `outcome` to `dir`'s record of ended tasks ([`ENDED`]) and flushes it.
pub fn record_end(dir: &Path, outcome: &sarp_wire::TaskOutcome) -> Result<(), JournalError> {
    let path = dir.join(ENDED);
    let mut line = serde_json::to_vec(outcome).map_err(|e| JournalError::Bad {
        path: path.clone(),
        line: 0,
        message: e.to_string(),
    })?;
    line.push(b'\n');
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .map_err(io(&path))?;
    f.write_all(&line)
        .and_then(|_| f.flush())
        .map_err(io(&path))
}

/// The last `keep` ended tasks of `dir`'s record ([`ENDED`]), oldest first; none if there is
/// no record. A line that does not parse (a torn last write) is passed over. The record is
/// rewritten with only those, so that it stays small.
pub fn ended(dir: &Path, keep: usize) -> Result<Vec<sarp_wire::TaskOutcome>, JournalError> {
    let path = dir.join(ENDED);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(io(&path)(e)),
    };
    let all: Vec<sarp_wire::TaskOutcome> = text
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    let kept = all[all.len().saturating_sub(keep)..].to_vec();
    let mut compact = Vec::new();
    for o in &kept {
        compact.extend(serde_json::to_vec(o).unwrap_or_default());
        compact.push(b'\n');
    }
    let tmp = dir.join(format!("{ENDED}.tmp"));
    std::fs::write(&tmp, &compact)
        .and_then(|_| std::fs::rename(&tmp, &path))
        .map_err(io(&path))?;
    Ok(kept)
}

/// The journals in `dir` (none if it does not exist), oldest name first.
pub fn list(dir: &Path) -> Result<Vec<PathBuf>, JournalError> {
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(io(dir)(e)),
    };
    let mut out = Vec::new();
    for e in entries {
        let path = e.map_err(io(dir))?.path();
        if path
            .file_name()
            .and_then(|n| n.to_str())
            .is_some_and(|n| n.ends_with(SUFFIX))
        {
            out.push(path);
        }
    }
    out.sort();
    Ok(out)
}

/// Reads a journal back. A last line without its newline, or one that does not parse, is a
/// torn tail: cut from the file (`cut_bytes`); a bad line before the last one is an error.
pub fn read(path: &Path) -> Result<Resumed, JournalError> {
    let bytes = std::fs::read(path).map_err(io(path))?;
    let bad = |line: usize, message: String| JournalError::Bad {
        path: path.to_owned(),
        line,
        message,
    };
    let mut header: Option<Header> = None;
    let mut rounds = Vec::new();
    let mut good = 0usize;
    let mut lines = bytes
        .split_inclusive(|&b| b == b'\n')
        .enumerate()
        .peekable();
    while let Some((i, line)) = lines.next() {
        let last = lines.peek().is_none();
        let whole = line.ends_with(b"\n");
        let parsed = if !whole {
            Err("no newline".to_owned())
        } else if header.is_none() {
            serde_json::from_slice::<Header>(line)
                .map(|h| header = Some(h))
                .map_err(|e| e.to_string())
        } else {
            serde_json::from_slice::<RoundRecord>(line)
                .map(|r| rounds.push(r))
                .map_err(|e| e.to_string())
        };
        match parsed {
            Ok(()) => good += line.len(),
            Err(_) if last => break,
            Err(e) => return Err(bad(i + 1, e)),
        }
    }
    let header = header.ok_or_else(|| bad(1, "no task header".into()))?;
    let cut_bytes = (bytes.len() - good) as u64;
    if cut_bytes > 0 {
        let f = std::fs::OpenOptions::new()
            .write(true)
            .open(path)
            .map_err(io(path))?;
        f.set_len(good as u64).map_err(io(path))?;
    }
    Ok(Resumed {
        header,
        rounds,
        cut_bytes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ended_task(id: &str) -> sarp_wire::TaskOutcome {
        sarp_wire::TaskOutcome {
            task_id: id.into(),
            reported_location: Some(2),
            total_cost: 3.5,
            steps: 4,
            reason: "reported".into(),
        }
    }

    #[test]
    fn the_record_of_ended_tasks_keeps_the_last_ones_and_passes_over_a_torn_line() {
        let dir = tempfile::tempdir().unwrap();
        assert!(ended(dir.path(), 10).unwrap().is_empty(), "no record yet");
        for id in ["a", "b", "c"] {
            record_end(dir.path(), &ended_task(id)).unwrap();
        }
        // A write torn by a kill.
        let path = dir.path().join(ENDED);
        let mut text = std::fs::read_to_string(&path).unwrap();
        text.push_str("{\"task_id\":\"d\",\"repo");
        std::fs::write(&path, text).unwrap();
        let kept = ended(dir.path(), 2).unwrap();
        assert_eq!(kept, [ended_task("b"), ended_task("c")]);
        // Rewritten with only those: read again, the same.
        assert_eq!(ended(dir.path(), 10).unwrap(), kept);
        // Not a journal.
        assert!(list(dir.path()).unwrap().is_empty());
    }

    fn spec(id: &str) -> TaskSpec {
        TaskSpec {
            task_id: id.into(),
            scene: "FloorPlan1".into(),
            target: "Pot".into(),
            robots: vec!["r1".into(), "r2".into()],
            start_waypoints: vec![0, 3],
            seed: 1,
        }
    }

    fn round(k: usize) -> RoundRecord {
        RoundRecord {
            inactive: vec![],
            observations: vec![Looked {
                robot: 0,
                action: Some(k),
                waypoint: k,
                detected: k % 2 == 0,
                cost: 1.5,
            }],
            lambda: (k == 2).then(|| vec![0.5, 1.0]),
        }
    }

    #[test]
    fn a_journal_reads_back_and_goes_when_the_task_ends() {
        let dir = tempfile::tempdir().unwrap();
        let header = Header {
            spec: spec("a/b 1"),
            prior: Some(vec![0.2, 0.8]),
            coordination: Coordination::None,
            first_look: FirstLook::Use,
            turn_order: TurnOrder::Mass,
        };
        let mut j = Journal::create(dir.path(), &header).unwrap();
        for k in 0..3 {
            j.round(&round(k)).unwrap();
        }
        let paths = list(dir.path()).unwrap();
        assert_eq!(paths.len(), 1);
        assert!(paths[0].ends_with("a%2fb%201.task.jsonl"), "{paths:?}");
        let back = read(&paths[0]).unwrap();
        assert_eq!(back.header, header);
        assert_eq!(back.rounds, (0..3).map(round).collect::<Vec<_>>());
        assert_eq!(back.cut_bytes, 0);
        let mut j = Journal::reopen(&paths[0]).unwrap();
        j.round(&round(3)).unwrap();
        assert_eq!(read(&paths[0]).unwrap().rounds.len(), 4);
        j.finish().unwrap();
        assert!(list(dir.path()).unwrap().is_empty());
        assert!(list(&dir.path().join("none")).unwrap().is_empty());
    }

    /// A journal from before the header said how its rounds were decided resumes as they were
    /// decided then (sequential coordination, no first look); one that names a rule no agent
    /// knows is refused, not resumed another way.
    #[test]
    fn a_header_says_how_the_rounds_were_decided() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("old.task.jsonl");
        let old = serde_json::json!({ "spec": spec("old"), "prior": null });
        std::fs::write(&path, format!("{old}\n")).unwrap();
        let back = read(&path).unwrap();
        assert_eq!(back.header.coordination, Coordination::Sequential);
        assert_eq!(back.header.first_look, FirstLook::Skip);
        assert_eq!(back.header.turn_order, TurnOrder::Task);
        let bad = serde_json::json!({
            "spec": spec("bad"), "prior": null, "coordination": "none", "first_look": "twice"
        });
        std::fs::write(
            &path,
            format!("{bad}\n{}\n", serde_json::to_string(&round(0)).unwrap()),
        )
        .unwrap();
        let e = read(&path).unwrap_err().to_string();
        assert!(e.contains("line 1") && e.contains("twice"), "{e}");
    }

    #[test]
    fn a_torn_last_line_is_cut_and_a_bad_middle_line_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let header = Header {
            spec: spec("t"),
            prior: None,
            coordination: Coordination::Sequential,
            first_look: FirstLook::Skip,
            turn_order: TurnOrder::Task,
        };
        let mut j = Journal::create(dir.path(), &header).unwrap();
        j.round(&round(0)).unwrap();
        j.round(&round(1)).unwrap();
        let path = list(dir.path()).unwrap().remove(0);
        let whole = std::fs::read(&path).unwrap();
        std::fs::write(&path, &whole[..whole.len() - 5]).unwrap();
        let back = read(&path).unwrap();
        assert_eq!(back.rounds, vec![round(0)], "the torn round is not loaded");
        assert!(back.cut_bytes > 0);
        assert_eq!(
            std::fs::metadata(&path).unwrap().len(),
            whole.len() as u64 - 5 - back.cut_bytes,
            "cut from the file"
        );
        assert_eq!(read(&path).unwrap().cut_bytes, 0);

        let mut text = std::fs::read_to_string(&path).unwrap();
        text.push_str("{not json\n");
        text.push_str(&serde_json::to_string(&round(2)).unwrap());
        text.push('\n');
        std::fs::write(&path, text).unwrap();
        let e = read(&path).unwrap_err().to_string();
        assert!(e.contains("line 3") && e.contains(".task.jsonl"), "{e}");
    }
}
