//! Replay: a recording published back onto the bus, as it was recorded.
//!
//! Each message goes out on its recorded key expression with its recorded Zenoh encoding and
//! its bytes untouched (envelopes keep their original sender, sequence number and stamp, so
//! receivers' gap and duplicate counts mean what they meant live). Recorded liveliness changes
//! (`@liveliness/<key>` channels) become real tokens again: declared at a put, undeclared at
//! the matching delete. Timing is the recorded receive time (log time), scaled by the speed,
//! or none at all.
//!
//! Nothing is dropped on the way: every put uses reliable delivery with blocking congestion
//! control, so when a subscriber falls behind, Zenoh's queues fill and the replay waits for
//! it (an as-fast-as-possible replay runs at the pace of the slowest subscriber) instead of
//! discarding messages.

use sarp_bus::bus::ZEncoding;
use sarp_bus::{Bus, BusError, LivelinessToken};
use sarp_mcap::reader::key_matches;
use sarp_mcap::{RecordedMessage, Recording};
use std::collections::{BTreeMap, HashMap};
use std::time::{Duration, Instant};

/// How fast to replay.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pace {
    /// Recorded timing divided by this factor (2.0: twice as fast).
    Speed(f64),
    /// No waiting between messages; only the bus's back-pressure paces the replay.
    AsFastAsPossible,
}

impl Pace {
    /// The speed factor (`None`: as fast as possible), or the error a bad factor is.
    pub fn speed(self) -> Result<Option<f64>, ReplayError> {
        match self {
            Pace::Speed(s) if s.is_finite() && s > 0.0 => Ok(Some(s)),
            Pace::Speed(s) => Err(ReplayError::Speed(s)),
            Pace::AsFastAsPossible => Ok(None),
        }
    }
}

/// What to replay.
#[derive(Debug, Clone)]
pub struct ReplayOptions {
    pub pace: Pace,
    /// Only topics matching one of these key expressions (empty: all). A liveliness channel
    /// `@liveliness/<key>` matches through its token key.
    pub topics: Vec<String>,
    /// Re-declare recorded liveliness tokens.
    pub liveliness: bool,
}

impl Default for ReplayOptions {
    fn default() -> Self {
        Self {
            pace: Pace::Speed(1.0),
            topics: Vec::new(),
            liveliness: true,
        }
    }
}

/// What a replay did.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct ReplayReport {
    /// Data messages published.
    pub published: u64,
    /// Liveliness tokens declared (and undeclared, where the recording says so).
    pub tokens_declared: u64,
    pub tokens_undeclared: u64,
    /// Messages of the recording left out by the topic filter.
    pub filtered_out: u64,
    /// Published messages per topic.
    pub per_topic: BTreeMap<String, u64>,
    /// Span of the replayed messages' log times, and the wall time the replay took.
    pub recorded_s: f64,
    pub wall_s: f64,
    /// Set when the recording was cut short (no summary): replayed up to the cut.
    pub truncated: Option<String>,
}

/// A replay that could not go on.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("--speed {0}: expected a positive, finite factor")]
    Speed(f64),
    #[error("cannot publish recorded message {index} on {topic}")]
    Publish {
        index: usize,
        topic: String,
        #[source]
        source: BusError,
    },
    #[error("cannot declare recorded liveliness token {key}")]
    Token {
        key: String,
        #[source]
        source: BusError,
    },
}

/// The recorded messages a replay with these topic filters publishes, in log-time order.
/// Pure: what `replay` will do, for previews and tests.
pub fn select<'a>(recording: &'a Recording, options: &ReplayOptions) -> Vec<&'a RecordedMessage> {
    let mut out: Vec<&RecordedMessage> = recording
        .messages
        .iter()
        .filter(|m| {
            let key = token_key(m).unwrap_or(&m.topic);
            if m.is_liveliness() && !options.liveliness {
                return false;
            }
            options.topics.is_empty() || options.topics.iter().any(|t| key_matches(t, key))
        })
        .collect();
    // The file is in chunk order, which is log-time order for our recorder; sort anyway
    // (stable: equal times keep file order) so a merged or foreign file replays in time order.
    out.sort_by_key(|m| m.log_time_ns);
    out
}

fn token_key(m: &RecordedMessage) -> Option<&str> {
    m.topic.strip_prefix(sarp_mcap::LIVELINESS_PREFIX)
}

fn liveliness_put(m: &RecordedMessage) -> bool {
    serde_json::from_slice::<serde_json::Value>(&m.data)
        .ok()
        .and_then(|v| v.get("kind").and_then(|k| k.as_str()).map(|k| k == "put"))
        .unwrap_or(false)
}

/// Publishes the selected messages of `recording` on `bus`, as recorded (key, encoding,
/// payload; blocking congestion control, reliable). Tokens it declared are undeclared before it
/// returns. `on_message` sees each message after it is published.
pub async fn replay(
    bus: &Bus,
    recording: &Recording,
    options: &ReplayOptions,
    mut on_message: impl FnMut(&RecordedMessage),
) -> Result<ReplayReport, ReplayError> {
    let speed = options.pace.speed()?;
    let selected = select(recording, options);
    let mut report = ReplayReport {
        filtered_out: (recording.messages.len() - selected.len()) as u64,
        truncated: recording.info.truncated.clone(),
        ..Default::default()
    };
    let (Some(first), Some(last)) = (selected.first(), selected.last()) else {
        return Ok(report);
    };
    let t0 = first.log_time_ns;
    report.recorded_s = last.log_time_ns.saturating_sub(t0) as f64 / 1e9;
    let started = Instant::now();
    let mut tokens: HashMap<String, LivelinessToken> = HashMap::new();
    for (index, m) in selected.iter().enumerate() {
        if let Some(speed) = speed {
            let due =
                Duration::from_secs_f64(m.log_time_ns.saturating_sub(t0) as f64 / 1e9 / speed);
            if let Some(wait) = due.checked_sub(started.elapsed()) {
                tokio::time::sleep(wait).await;
            }
        }
        if let Some(key) = token_key(m) {
            if liveliness_put(m) {
                let token = bus
                    .declare_token(key)
                    .await
                    .map_err(|source| ReplayError::Token {
                        key: key.to_owned(),
                        source,
                    })?;
                if tokens.insert(key.to_owned(), token).is_none() {
                    report.tokens_declared += 1;
                }
            } else if let Some(token) = tokens.remove(key) {
                let _ = token.undeclare().await;
                report.tokens_undeclared += 1;
            }
        } else {
            let encoding = m
                .zenoh_encoding
                .as_deref()
                .map(ZEncoding::from)
                .unwrap_or_default();
            bus.put_raw(&m.topic, m.data.clone(), encoding)
                .await
                .map_err(|source| ReplayError::Publish {
                    index,
                    topic: m.topic.clone(),
                    source,
                })?;
            report.published += 1;
            *report.per_topic.entry(m.topic.clone()).or_default() += 1;
        }
        on_message(m);
    }
    for (_, token) in tokens.drain() {
        let _ = token.undeclare().await;
        report.tokens_undeclared += 1;
    }
    report.wall_s = started.elapsed().as_secs_f64();
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use sarp_mcap::{Incoming, RecordingWriter};
    use std::io::Cursor;

    fn recording() -> Recording {
        let mut w = RecordingWriter::new(Cursor::new(Vec::new())).unwrap();
        let msgs = [
            ("sarp/f/robot/r1/observation", 30),
            ("sarp/f/robot/r2/observation", 10),
            ("sarp/f/graph/delta", 20),
        ];
        for (key, t) in msgs {
            w.write(&Incoming {
                key: key.into(),
                zenoh_encoding: "application/json".into(),
                payload: b"{}".to_vec(),
                log_time_ns: t,
            })
            .unwrap();
        }
        w.write(&Incoming::liveliness("sarp/f/robot/r1/alive", true, 5))
            .unwrap();
        let bytes = w.finish().unwrap().into_inner();
        Recording::from_bytes(&bytes).unwrap()
    }

    #[test]
    fn selection_filters_by_topic_and_orders_by_log_time() {
        let rec = recording();
        let all = select(&rec, &ReplayOptions::default());
        let times: Vec<u64> = all.iter().map(|m| m.log_time_ns).collect();
        assert_eq!(times, vec![5, 10, 20, 30]);
        let robots = ReplayOptions {
            topics: vec!["sarp/f/robot/**".into()],
            ..Default::default()
        };
        let topics: Vec<&str> = select(&rec, &robots)
            .iter()
            .map(|m| m.topic.as_str())
            .collect();
        // The liveliness channel matches through its token key.
        assert_eq!(
            topics,
            vec![
                "@liveliness/sarp/f/robot/r1/alive",
                "sarp/f/robot/r2/observation",
                "sarp/f/robot/r1/observation"
            ]
        );
        let no_tokens = ReplayOptions {
            liveliness: false,
            ..robots
        };
        assert_eq!(select(&rec, &no_tokens).len(), 2);
    }
}
