//! Graph fusion's decisions, without the bus: the sans-I/O core that `run` adapts.
//!
//! [`FusionCore`] owns the global graph, its durable store and the snapshot query budget. It is
//! handed the time and one event (a local graph that passed the subscription's gate, a
//! snapshot query) and returns the [`Output`]s the adapter carries out in order: publish a
//! delta, announce the version, reply with the snapshot, set a status figure, record a
//! [`Note`].
//!
//! The core owns the [`GraphStore`] and calls it itself: the write-ahead rule (a delta is
//! stored before it is published, and one that cannot be stored stops the service) is a
//! decision, and keeping it here means an output the core returns has been stored already,
//! whoever carries it out. The store's file I/O is synchronous and depends on nothing but its
//! directory, so a simulator runs the core as it is, with the state directory in a temporary
//! one. No clock, channel or async here: the same events at the same times give the same
//! outputs.

use crate::{FusionServiceError, FusionSettings};
use sarp_bus::core::{Note, Now};
use sarp_fusion::{FusionError, GlobalGraph};
use sarp_store::{GraphStore, Recovery, StoreError};
use sarp_wire::{GraphDelta, GraphSnapshot, LocalSceneGraph, Rejection};
use std::path::Path;

/// What the adapter does for the core, in the order given.
#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    /// Publish a fused image's delta on `graph/delta` (stored already, with a state directory).
    Delta(GraphDelta),
    /// Publish the restored version ([`GraphDelta::announcement`]) on `graph/delta`, once a
    /// delta subscriber is known (a put before any goes nowhere), so that followers at another
    /// version re-sync by snapshot.
    Announce(GraphDelta),
    /// Answer the snapshot query being handled with the whole graph.
    SnapshotReply(GraphSnapshot),
    /// Set the status figure `name` to `value` (a level, where a [`Note::Count`] adds).
    Gauge { name: &'static str, value: f64 },
    /// Count or log it ([`Note::record`]).
    Note(Note),
}

/// A delta that could not be stored: the service stops, so nothing unstored is published.
#[derive(Debug, thiserror::Error)]
#[error("cannot store delta {version}")]
pub struct StoreFailed {
    pub version: u64,
    #[source]
    pub source: StoreError,
}

/// A token bucket for snapshot queries: `rate` a second, at most `rate` at once. Time is the
/// caller's (seconds), so it is tested without a clock.
#[derive(Debug, Clone)]
pub struct QueryBudget {
    rate: f64,
    tokens: f64,
    last_s: Option<f64>,
}

impl QueryBudget {
    pub fn new(rate: f64) -> Self {
        Self {
            rate,
            tokens: rate,
            last_s: None,
        }
    }

    /// Whether a query at time `now_s` may be answered (and spends a token if so).
    pub fn take(&mut self, now_s: f64) -> bool {
        if let Some(last) = self.last_s {
            self.tokens = (self.tokens + (now_s - last).max(0.0) * self.rate).min(self.rate);
        }
        self.last_s = Some(now_s);
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

/// The global graph, its store and the query budget; see the module doc.
#[derive(Debug)]
pub struct FusionCore {
    graph: GlobalGraph,
    store: Option<GraphStore>,
    budget: QueryBudget,
}

impl FusionCore {
    /// Checks the settings and starts from the state directory's graph, or an empty one. The
    /// outputs are the restore's account (a cut log tail, the restored version) and the
    /// graph's first figures, for before anything is published.
    pub fn open(settings: &FusionSettings) -> Result<(Self, Vec<Output>), FusionServiceError> {
        // The settings first, so a bad one is named as such rather than as a store error.
        let empty = GlobalGraph::new(settings.config()).map_err(FusionServiceError::Settings)?;
        check_query_rate(settings.snapshot_queries_per_s).map_err(FusionServiceError::Settings)?;
        let mut out = Vec::new();
        let (graph, store) = match &settings.state_dir {
            None => (empty, None),
            Some(dir) => {
                let (store, graph, rec) =
                    GraphStore::open(dir, settings.config(), settings.store_options())
                        .map_err(FusionServiceError::Store)?;
                restored(dir, &rec, &mut out);
                (graph, Some(store))
            }
        };
        let core = Self {
            graph,
            store,
            budget: QueryBudget::new(settings.snapshot_queries_per_s),
        };
        out.push(gauge("graph_version", core.graph.version() as f64));
        out.push(gauge("instances", core.graph.len() as f64));
        Ok((core, out))
    }

    /// Once the subscriptions are up: with a state directory, the announcement of the version
    /// the graph came back at (the last one published); then the start's log line.
    pub fn start(&mut self, _now: Now) -> Vec<Output> {
        let mut out = Vec::new();
        if self.store.is_some() {
            out.push(Output::Announce(GraphDelta::announcement(
                self.graph.version(),
            )));
        }
        out.push(Output::Note(Note::info(format!(
            "graph fusion up: version {}, {} instances",
            self.graph.version(),
            self.graph.len()
        ))));
        out
    }

    /// A robot's local graph, admitted on `key`: fused into one delta (also when it changes
    /// nothing, so the policy learns the image is in), stored, then published; or refused.
    pub fn on_perception(
        &mut self,
        _now: Now,
        key: &str,
        local: &LocalSceneGraph,
    ) -> Result<Vec<Output>, StoreFailed> {
        let delta = match self.graph.fuse(local) {
            Ok(delta) => delta,
            Err(e) => {
                let why = Rejection::invalid("local graph", e);
                return Ok(vec![Output::Note(Note::reject(key, why))]);
            }
        };
        let mut out = Vec::new();
        self.store(&delta, &mut out)?;
        out.push(Output::Delta(delta));
        self.push_figures(&mut out);
        Ok(out)
    }

    /// A snapshot query on `key` at `now`: the whole graph, or, past the budget, nothing (the
    /// querier gets no reply at once rather than a timeout) and a rejection. The selector's
    /// parameters are not read: any query gets the whole graph.
    pub fn on_snapshot_query(&mut self, now: Now, key: &str) -> Vec<Output> {
        if !self.budget.take(now.as_secs_f64()) {
            let why = Rejection::Overloaded("the snapshot query budget");
            return vec![Output::Note(Note::reject(key, why))];
        }
        vec![Output::SnapshotReply(self.graph.snapshot())]
    }

    pub fn graph(&self) -> &GlobalGraph {
        &self.graph
    }

    /// The graph, for when the service stops.
    pub fn into_graph(self) -> GlobalGraph {
        self.graph
    }

    /// Write-ahead: appends `delta` to the store (compacting when due) before it is published.
    fn store(&mut self, delta: &GraphDelta, out: &mut Vec<Output>) -> Result<(), StoreFailed> {
        let Some(store) = self.store.as_mut() else {
            return Ok(());
        };
        let snapshot = store
            .record(delta, &self.graph)
            .map_err(|source| StoreFailed {
                version: delta.version,
                source,
            })?;
        if snapshot {
            out.push(Output::Note(Note::count("snapshots_written")));
        }
        out.push(gauge("log_bytes", store.log_bytes() as f64));
        Ok(())
    }

    /// The graph's figures after a fused image.
    fn push_figures(&self, out: &mut Vec<Output>) {
        let g = &self.graph;
        out.extend([
            gauge("graph_version", g.version() as f64),
            gauge("instances", g.len() as f64),
            gauge("relations", g.relation_count() as f64),
            gauge("forgotten", g.forgotten() as f64),
            gauge("forgotten_by_misses", g.forgotten_by_misses() as f64),
        ]);
    }
}

fn gauge(name: &'static str, value: f64) -> Output {
    Output::Gauge { name, value }
}

/// A budget under one query a second would never refill to answer one.
fn check_query_rate(rate: f64) -> Result<(), FusionError> {
    if rate.is_finite() && rate >= 1.0 {
        return Ok(());
    }
    Err(FusionError::BadConfig(format!(
        "snapshot_queries_per_s {rate} must be at least 1"
    )))
}

/// The account of a restore from `dir`: a cut log tail (warned of and counted), the restored
/// version, and a log line of what was read.
fn restored(dir: &Path, rec: &Recovery, out: &mut Vec<Output>) {
    if let Some(cut) = &rec.cut {
        let warning = format!("graph state in {}: {cut}", dir.display());
        out.push(Output::Note(Note::warn(warning)));
        out.push(gauge("log_tail_cut_bytes", cut.dropped_bytes as f64));
    }
    out.push(gauge(
        "log_tail_cut",
        f64::from(u8::from(rec.cut.is_some())),
    ));
    out.push(gauge("restored_version", rec.version as f64));
    out.push(Output::Note(Note::info(format!(
        "graph restored from {}: version {}, {} instances, snapshot {:?}, {} replayed, \
         {} snapshot bytes, {} log bytes",
        dir.display(),
        rec.version,
        rec.instances,
        rec.snapshot_version,
        rec.replayed,
        rec.snapshot_bytes,
        rec.log_bytes
    ))));
}

#[cfg(test)]
mod tests {
    use super::*;
    use sarp_wire::{Detection, Relation};
    use std::path::PathBuf;
    use std::time::Duration;

    const KEY: &str = "sarp/f/graph/local/r1";

    /// An object of an image: its label and world point.
    type Object = (&'static str, [f64; 3]);

    /// An image of `robot` from (0, 1.5, 0) facing +z, seeing `objects`.
    fn image(robot: &str, seq: u64, objects: &[Object]) -> LocalSceneGraph {
        let mut g = LocalSceneGraph {
            robot_id: robot.into(),
            seq,
            stamp_ns: seq,
            pose: Default::default(),
            detections: vec![],
            relations: vec![],
        };
        g.pose.translation = [0.0, 1.5, 0.0].into();
        g.detections = objects
            .iter()
            .map(|(label, p)| Detection {
                label: (*label).into(),
                score: 0.9,
                bbox_xyxy: [0.0; 4],
                centroid_camera: g.pose.inverse_transform_point(&(*p).into()),
            })
            .collect();
        g
    }

    fn table() -> Object {
        ("Table", [0.0, 0.8, 1.0])
    }

    /// A state directory of its own, removed when dropped.
    struct StateDir(PathBuf);

    impl StateDir {
        fn new(name: &str) -> Self {
            let dir = std::env::temp_dir()
                .join(format!("graph-fusion-core-{name}-{}", std::process::id()));
            let _ = std::fs::remove_dir_all(&dir);
            Self(dir)
        }
    }

    impl Drop for StateDir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    /// Settings with forgetting only by the seen-once window, and `state_dir`.
    fn settings(state_dir: Option<&Path>) -> FusionSettings {
        FusionSettings {
            forget_after_images: Some(3),
            view_range_m: None,
            state_dir: state_dir.map(Path::to_path_buf),
            ..FusionSettings::default()
        }
    }

    fn deltas(out: &[Output]) -> Vec<&GraphDelta> {
        out.iter()
            .filter_map(|o| match o {
                Output::Delta(d) | Output::Announce(d) => Some(d),
                _ => None,
            })
            .collect()
    }

    fn figure(out: &[Output], name: &str) -> Option<f64> {
        out.iter().rev().find_map(|o| match o {
            Output::Gauge { name: n, value } if *n == name => Some(*value),
            _ => None,
        })
    }

    fn replies(core: &mut FusionCore, at_s: f64, n: usize) -> usize {
        (0..n)
            .filter(|_| {
                let out = core.on_snapshot_query(Duration::from_secs_f64(at_s), "q");
                matches!(out.as_slice(), [Output::SnapshotReply(_)])
            })
            .count()
    }

    #[test]
    fn a_perception_fuses_into_a_delta_with_the_next_version_and_its_figures() {
        let (mut core, opened) = FusionCore::open(&settings(None)).unwrap();
        assert_eq!(figure(&opened, "graph_version"), Some(0.0));
        let start = core.start(Duration::ZERO);
        assert!(
            deltas(&start).is_empty(),
            "no state directory: no announcement"
        );
        let out = core
            .on_perception(Duration::from_secs(1), KEY, &image("r1", 1, &[table()]))
            .unwrap();
        let [d] = deltas(&out)[..] else {
            panic!("{out:?}")
        };
        assert!(matches!(out[0], Output::Delta(_)));
        assert_eq!((d.base_version, d.version), (0, 1));
        assert_eq!((d.source_robot.as_str(), d.source_seq), ("r1", 1));
        assert_eq!(d.instances.len(), 1);
        assert_eq!(figure(&out, "graph_version"), Some(1.0));
        assert_eq!(figure(&out, "instances"), Some(1.0));
        // The same table again changes nothing but is still a delta: the image is in.
        let out = core
            .on_perception(Duration::from_secs(2), KEY, &image("r1", 2, &[table()]))
            .unwrap();
        let d = deltas(&out)[0];
        assert_eq!((d.base_version, d.source_seq), (1, 2));
        assert_eq!(core.graph().version(), d.version);
    }

    #[test]
    fn a_graph_fusion_cannot_take_is_rejected_and_publishes_nothing() {
        let (mut core, _) = FusionCore::open(&settings(None)).unwrap();
        let mut bad = image("r1", 1, &[table()]);
        bad.relations.push(Relation {
            subject: 0,
            predicate: "on".into(),
            object: 3,
            score: 0.9,
        });
        let out = core.on_perception(Duration::ZERO, KEY, &bad).unwrap();
        match out.as_slice() {
            [Output::Note(Note::Reject { key, why })] => {
                assert_eq!(key, KEY);
                assert_eq!(why.reason(), sarp_wire::Reason::InvalidContent, "{why}");
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(core.graph().version(), 0);
    }

    #[test]
    fn a_restart_comes_back_at_the_last_published_version_and_announces_it() {
        let dir = StateDir::new("restart");
        let (mut core, opened) = FusionCore::open(&settings(Some(&dir.0))).unwrap();
        assert_eq!(figure(&opened, "restored_version"), Some(0.0));
        assert_eq!(figure(&opened, "log_tail_cut"), Some(0.0));
        let first = core.start(Duration::ZERO);
        assert_eq!(deltas(&first), [&GraphDelta::announcement(0)]);
        let mut published = 0;
        for seq in 1..=3 {
            let at = Duration::from_secs(seq);
            let ghost = ("Mug", [seq as f64, 0.9, 2.0]);
            let out = core
                .on_perception(at, KEY, &image("r1", seq, &[table(), ghost]))
                .unwrap();
            published = deltas(&out)[0].version;
            assert!(figure(&out, "log_bytes").unwrap() > 0.0);
        }
        assert_eq!(published, 3, "each image added its mug");
        let before = core.graph().snapshot();
        drop(core);

        let (mut again, opened) = FusionCore::open(&settings(Some(&dir.0))).unwrap();
        assert_eq!(figure(&opened, "restored_version"), Some(published as f64));
        assert_eq!(again.graph().snapshot(), before);
        let out = again.start(Duration::ZERO);
        assert!(matches!(out[0], Output::Announce(_)), "{out:?}");
        assert_eq!(deltas(&out), [&GraphDelta::announcement(published)]);
        // And it goes on from there.
        let out = again
            .on_perception(Duration::from_secs(9), KEY, &image("r1", 4, &[table()]))
            .unwrap();
        assert_eq!(deltas(&out)[0].base_version, published);
    }

    #[test]
    fn the_snapshot_budget_refuses_past_its_rate_by_the_time_it_is_given() {
        let s = FusionSettings {
            snapshot_queries_per_s: 2.0,
            ..settings(None)
        };
        let (mut core, _) = FusionCore::open(&s).unwrap();
        assert_eq!(replies(&mut core, 10.0, 5), 2, "a burst of the rate");
        match core.on_snapshot_query(Duration::from_secs(10), "sarp/f/graph/snapshot")[..] {
            [Output::Note(Note::Reject { ref key, ref why })] => {
                assert_eq!(key, "sarp/f/graph/snapshot");
                assert_eq!(why.reason(), sarp_wire::Reason::Overloaded);
            }
            ref other => panic!("{other:?}"),
        }
        assert_eq!(replies(&mut core, 10.4, 5), 0, "0.8 of a token");
        assert_eq!(
            replies(&mut core, 10.5, 5),
            1,
            "a second at 2/s gives 2; 1 spent"
        );
        assert_eq!(replies(&mut core, 1000.0, 5), 2, "no more than the burst");
    }

    #[test]
    fn settings_under_one_query_a_second_are_refused() {
        for rate in [0.5, f64::NAN, f64::INFINITY] {
            let s = FusionSettings {
                snapshot_queries_per_s: rate,
                ..settings(None)
            };
            let e = FusionCore::open(&s).unwrap_err();
            assert!(matches!(e, FusionServiceError::Settings(_)), "{rate}: {e}");
        }
    }

    #[test]
    fn an_instance_seen_once_is_forgotten_in_a_delta_s_removed() {
        let (mut core, _) = FusionCore::open(&settings(None)).unwrap();
        let ghost = ("Mug", [2.0, 0.9, 3.0]);
        let out = core
            .on_perception(Duration::ZERO, KEY, &image("r1", 0, &[table(), ghost]))
            .unwrap();
        let mug = deltas(&out)[0]
            .instances
            .iter()
            .find(|i| i.label == "Mug")
            .unwrap()
            .id;
        let removed: Vec<Vec<u64>> = (1..=3)
            .map(|seq| {
                let at = Duration::from_secs(seq);
                let out = core
                    .on_perception(at, KEY, &image("r1", seq, &[table()]))
                    .unwrap();
                deltas(&out)[0].removed.clone()
            })
            .collect();
        assert_eq!(removed, [vec![], vec![], vec![mug]]);
        assert_eq!(core.graph().forgotten(), 1);
    }
}
