//! The relay's decisions, without the bus: the sans-I/O core that `run` adapts.
//!
//! [`RelayCore`] is handed each raw sample (its key, MIME type and bytes) with the time and
//! returns what to do: forward the local scene graph it makes to the robot's `graph/local` key,
//! or count the rejection. It holds only the fleet's keys and the label vocabulary; no clock,
//! channel or async, so the same samples give the same outputs under the bus and under a
//! simulated network.

use crate::convert;
use sarp_bus::core::{Note, Now};
use sarp_wire::keys::Keys;
use sarp_wire::perception::LabelSet;
use sarp_wire::{LocalSceneGraph, Rejection};

/// What the adapter does for the core.
#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    /// Publish `graph` on `key` (the robot's `graph/local` key).
    Forward { key: String, graph: LocalSceneGraph },
    /// Count or log it ([`Note::record`]).
    Note(Note),
}

/// The relay's state: what it validates against and where it forwards to.
#[derive(Debug, Clone)]
pub struct RelayCore {
    keys: Keys,
    labels: LabelSet,
}

impl RelayCore {
    pub fn new(keys: Keys, labels: LabelSet) -> Self {
        Self { keys, labels }
    }

    /// Once the subscription is up: the start's log line.
    pub fn start(&self, _now: Now) -> Vec<Output> {
        let line = format!("perception relay up: {} labels", self.labels.len());
        vec![Output::Note(Note::info(line))]
    }

    /// A raw sample on `key` with MIME type `mime`: its local scene graph, forwarded, if it
    /// decodes, validates and is the graph of the robot its key names (the key is what a
    /// router's access control vouches for); otherwise its rejection.
    pub fn on_raw(&self, _now: Now, key: &str, mime: &str, bytes: &[u8]) -> Vec<Output> {
        let result = match self.keys.robot_of(key) {
            Some(robot) => convert(key, robot, mime, bytes, &self.labels),
            None => Err(Rejection::KeyMismatch {
                key: key.to_owned(),
                body: "a key with no robot".into(),
            }),
        };
        match result {
            Ok(graph) => vec![Output::Forward {
                key: self.keys.local_graph(&graph.robot_id),
                graph,
            }],
            Err(why) => vec![Output::Note(Note::reject(key, why))],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sarp_wire::perception::RawPerception;
    use sarp_wire::Reason;
    use std::time::Duration;

    use crate::tests::GOOD;

    fn core() -> RelayCore {
        RelayCore::new(Keys::new("f").unwrap(), LabelSet::new(["Apple"]))
    }

    /// The reason of the one rejection in `out`, and its key.
    fn rejection(out: &[Output]) -> (&str, Reason) {
        match out {
            [Output::Note(Note::Reject { key, why })] => (key, why.reason()),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_robot_s_raw_graph_is_forwarded_to_its_local_key() {
        let c = core();
        let raw = "sarp/f/robot/r1/perception/raw";
        let out = c.on_raw(Duration::ZERO, raw, "application/json", GOOD.as_bytes());
        let [Output::Forward { key, graph }] = &out[..] else {
            panic!("{out:?}")
        };
        assert_eq!(key, "sarp/f/graph/local/r1");
        assert_eq!((graph.robot_id.as_str(), graph.seq), ("r1", 1));
        // The simulator's bincode gives the same graph.
        let bin = sarp_wire::codec::encode(&RawPerception::from_local(graph));
        let again = c.on_raw(Duration::ZERO, raw, "application/octet-stream", &bin);
        assert_eq!(again, out);
    }

    #[test]
    fn spoofed_keyless_and_malformed_samples_are_rejected_on_their_key() {
        let c = core();
        let now = Duration::from_secs(3);
        let r2 = "sarp/f/robot/r2/perception/raw";
        let out = c.on_raw(now, r2, "application/json", GOOD.as_bytes());
        assert_eq!(rejection(&out), (r2, Reason::RobotMismatch));
        let keyless = "sarp/f/perception/raw";
        let out = c.on_raw(now, keyless, "application/json", GOOD.as_bytes());
        assert_eq!(rejection(&out), (keyless, Reason::KeyMismatch));
        let r1 = "sarp/f/robot/r1/perception/raw";
        let out = c.on_raw(now, r1, "application/json", b"{not json");
        assert_eq!(rejection(&out), (r1, Reason::Undecodable));
    }

    #[test]
    fn the_start_says_how_many_labels_it_checks_against() {
        match &core().start(Duration::ZERO)[..] {
            [Output::Note(Note::Log { message, .. })] => assert!(message.contains("1 labels")),
            other => panic!("{other:?}"),
        }
    }
}
