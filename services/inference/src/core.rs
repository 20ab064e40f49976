//! The inference service's decisions, without I/O: which graph it follows, when it asks for
//! fusion's snapshot, which requests wait and which are answered now.
//!
//! [`InferenceCore`] takes one event at a time with the time it happened ([`Now`]) and returns
//! the [`Output`]s its adapter carries out in order. It keeps a [`Follower`] (the graph, and the
//! images its deltas named) and the queue of requests waiting for their graph version and
//! images. A delta that does not follow its version, or graph fusion's announcement of another
//! version after a restart, makes it ask for the snapshot ([`Output::QuerySnapshot`]); the
//! adapter runs the query and hands the answer to [`InferenceCore::on_snapshot`] before any
//! other event. [`InferenceCore::answer_ready`] answers the due requests together on one graph
//! ([`answer_all`]); the adapter calls it once it has handed in every message already queued,
//! so that the requests a burst of deltas made ready are answered at once. Nothing here reads a
//! clock: the same events at the same times give the same outputs, to the last bit.

use crate::follower::Follower;
use crate::model::{answer_all, Datasets};
use sarp_bus::core::{Note, Now};
use sarp_context::{ContextCache, ContextOptions};
use sarp_fusion::{Followed, FusionError};
use sarp_wire::{
    GraphDelta, GraphSnapshot, LikelihoodReply, LikelihoodRequest, Rejection, Validate,
};
use std::time::Duration;

/// Most requests waiting for their graph version: a policy has one outstanding per task; more
/// than this is a flood, refused as `overloaded`.
pub const MAX_PENDING_REQUESTS: usize = 1_024;

/// How long after one snapshot query the next may follow when no delta brings the graph
/// forward (an announced restart whose snapshot did not come, requests ahead of the graph):
/// at most twice a second.
pub const RESYNC_EVERY: Duration = Duration::from_millis(500);

/// What the core needs besides its events.
#[derive(Debug, Clone)]
pub struct CoreOptions {
    /// The counts the answers read.
    pub datasets: Datasets,
    /// The Markov network and its potentials.
    pub context: ContextOptions,
    /// How long a request may wait for its graph version.
    pub request_timeout: Duration,
    /// The key snapshots are asked on, named in the rejection of one that fails its checks.
    pub snapshot_key: String,
}

/// What the adapter does for the core.
#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    /// Ask graph fusion for its snapshot, and hand the answer (or none) to
    /// [`InferenceCore::on_snapshot`] before anything else.
    QuerySnapshot,
    /// Publish the reply.
    Reply(LikelihoodReply),
    /// Set the status figures `graph_version` and `resyncs`.
    Figures { graph_version: u64, resyncs: u64 },
    /// Count or log it ([`Note::record`]).
    Note(Note),
}

impl From<Note> for Output {
    fn from(note: Note) -> Self {
        Output::Note(note)
    }
}

/// Why the snapshot was asked for: what follows once it is in.
#[derive(Debug)]
enum Asked {
    /// Joining the graph at start.
    Join,
    /// This delta did not follow the graph's version: applied after the snapshot, which may
    /// hold it already.
    Gap(GraphDelta),
    /// Graph fusion announced another version; `older_ok` when it came back behind us.
    Announced { older_ok: bool },
    /// The announced restart's snapshot had not come: asked again.
    AnnouncedAgain { older_ok: bool },
    /// Requests are ahead of the graph while no delta comes: a snapshot or deltas may have
    /// been missed.
    Behind,
}

impl Asked {
    /// Whether a snapshot older than the graph replaces it: only the leader's own, after it
    /// announced that it came back behind us.
    fn older_ok(&self) -> bool {
        matches!(
            self,
            Asked::Announced { older_ok: true } | Asked::AnnouncedAgain { older_ok: true }
        )
    }
}

/// A request waiting for its graph.
struct Pending {
    /// The key it came on, named if it cannot be answered.
    key: String,
    req: LikelihoodRequest,
    /// Until when it waits for its images.
    images_by: Now,
    /// Until when it waits at all.
    deadline: Now,
}

impl Pending {
    /// Whether to answer it now: its graph is there; or its image wait is over and the graph
    /// is at its version; or its time is up.
    fn due(&self, follower: &Follower, now: Now) -> bool {
        follower.ready_for(&self.req)
            || (self.has_version(follower) && self.images_by <= now)
            || self.deadline <= now
    }

    /// When the time alone makes it due: the end of its image wait once the graph is at its
    /// version, else its deadline.
    fn wakes_at(&self, follower: &Follower) -> Now {
        if self.has_version(follower) {
            self.images_by
        } else {
            self.deadline
        }
    }

    fn has_version(&self, follower: &Follower) -> bool {
        self.req.min_graph_version <= follower.graph.version()
    }
}

/// The inference service's protocol state: the followed graph, the snapshot query under way
/// and the requests waiting.
pub struct InferenceCore {
    options: CoreOptions,
    follower: Follower,
    pending: Vec<Pending>,
    /// The snapshot query under way, and why.
    asked: Option<Asked>,
    /// After a restarted fusion's announcement, until its snapshot is in: whether an older
    /// snapshot is welcome (the leader came back behind us).
    announced: Option<bool>,
    /// When the last snapshot was asked for by the time ([`RESYNC_EVERY`]).
    last_resync: Now,
    /// What the answers read off the followed graph, kept where it did not change.
    cache: ContextCache,
}

impl InferenceCore {
    pub fn new(options: CoreOptions) -> Result<Self, FusionError> {
        Ok(Self {
            options,
            follower: Follower::new()?,
            pending: Vec::new(),
            asked: None,
            announced: None,
            last_resync: Now::ZERO,
            cache: ContextCache::new(),
        })
    }

    /// The followed graph.
    pub fn follower(&self) -> &Follower {
        &self.follower
    }

    /// How many requests wait.
    pub fn pending(&self) -> usize {
        self.pending.len()
    }

    /// Joins the graph: asks for the snapshot, so that a late joiner catches up. The adapter
    /// calls it once, after subscribing to the deltas (so that none falls between the two).
    pub fn join(&mut self, now: Now) -> Vec<Output> {
        self.last_resync = now;
        self.ask(Asked::Join)
    }

    /// Applies one delta from fusion; a gap or a restarted leader's announcement asks for the
    /// snapshot. A delta's handling does not depend on the time.
    pub fn on_delta(&mut self, _now: Now, key: &str, delta: GraphDelta) -> Vec<Output> {
        let have = self.follower.graph.version();
        let mut out = Vec::new();
        match self.follower.apply(&delta) {
            Ok(Followed::Applied) => self.announced = None,
            Ok(Followed::AlreadyHad) => {}
            Ok(Followed::Resync { leader_behind }) if delta.is_announcement() => {
                let message = format!(
                    "graph fusion restarted at another version (have {have}, leader {}, leader \
                     behind: {leader_behind}), re-querying the snapshot",
                    delta.version
                );
                out.push(Note::warn(message).into());
                out.push(Note::count("leader_restarts").into());
                out.extend(self.ask(Asked::Announced {
                    older_ok: leader_behind,
                }));
                return out;
            }
            Ok(Followed::Resync { .. }) => {
                let message = format!(
                    "delta gap (have {have}, base {}), re-querying the snapshot",
                    delta.base_version
                );
                out.push(Note::warn(message).into());
                out.extend(self.ask(Asked::Gap(delta)));
                return out;
            }
            Err(e) => out.push(Note::reject(key, Rejection::invalid("graph delta", e)).into()),
        }
        out.push(self.figures());
        out
    }

    /// Takes fusion's answer to the last [`Output::QuerySnapshot`] (`None`: no snapshot came):
    /// a newer graph (or, after the leader announced it came back behind us, any) replaces the
    /// followed one, and what the query was for follows. A snapshot nobody asked for is
    /// ignored.
    pub fn on_snapshot(&mut self, _now: Now, snapshot: Option<GraphSnapshot>) -> Vec<Output> {
        let Some(asked) = self.asked.take() else {
            return Vec::new();
        };
        let mut out = Vec::new();
        let took = self.take(snapshot, asked.older_ok(), &mut out);
        match asked {
            Asked::Join if took => out.push(
                Note::info(format!(
                    "joined the graph by snapshot at version {}",
                    self.follower.graph.version()
                ))
                .into(),
            ),
            Asked::Gap(delta) => {
                if self.follower.apply(&delta).is_err() {
                    // The snapshot may hold the delta already.
                    self.follower.record_image(&delta);
                }
                out.push(self.figures());
            }
            Asked::Announced { older_ok } => {
                // A restarted fusion's queryable may not be routed yet when its announcement
                // arrives: an empty answer is asked again (`on_timer`).
                if !took {
                    self.announced = Some(older_ok);
                }
                out.push(self.figures());
            }
            Asked::AnnouncedAgain { .. } if took => {
                self.announced = None;
                out.push(self.figures());
            }
            Asked::Join | Asked::AnnouncedAgain { .. } | Asked::Behind => {}
        }
        out
    }

    /// Whether a request can be queued now: the refusal of a full queue, for the gate every
    /// message passes (`sarp_bus::service::Counters::admit_with`), which counts a refused
    /// request in its sender's sequence.
    pub fn admits_request(&self) -> Result<(), Rejection> {
        if self.pending.len() >= MAX_PENDING_REQUESTS {
            Err(Rejection::Overloaded("the request queue"))
        } else {
            Ok(())
        }
    }

    /// Queues a request that came on `key` until its graph is there: a flood of requests
    /// cannot grow the queue, beyond its bound they are refused.
    pub fn on_request(&mut self, now: Now, key: String, req: LikelihoodRequest) -> Vec<Output> {
        if let Err(why) = self.admits_request() {
            return vec![Note::reject(key, why).into()];
        }
        let timeout = self.options.request_timeout;
        let images_wait = Duration::from_millis(u64::from(req.images_wait_ms));
        self.pending.push(Pending {
            key,
            images_by: now + images_wait.min(timeout),
            deadline: now + timeout,
            req,
        });
        Vec::new()
    }

    /// Asks for the snapshot again when no delta brings the graph forward: after an announced
    /// restart whose snapshot did not come, or while requests are ahead of the graph; at most
    /// every [`RESYNC_EVERY`]. The adapter calls it at [`Self::next_deadline`] and after each
    /// batch of messages, before [`Self::answer_ready`].
    pub fn on_timer(&mut self, now: Now) -> Vec<Output> {
        if self.asked.is_some() || now.saturating_sub(self.last_resync) < RESYNC_EVERY {
            return Vec::new();
        }
        let asked = match self.announced {
            Some(older_ok) => Asked::AnnouncedAgain { older_ok },
            None if self.behind() => Asked::Behind,
            None => return Vec::new(),
        };
        self.last_resync = now;
        self.ask(asked)
    }

    /// Answers every due request together, on the graph there is (in their order, on up to as
    /// many threads as there are cores: [`answer_all`]); counts and logs those answered
    /// without their images or on an older graph than they asked for.
    pub fn answer_ready(&mut self, now: Now) -> Vec<Output> {
        let (ready, waiting): (Vec<_>, Vec<_>) = std::mem::take(&mut self.pending)
            .into_iter()
            .partition(|p| p.due(&self.follower, now));
        self.pending = waiting;
        if ready.is_empty() {
            return Vec::new();
        }
        let mut out: Vec<Output> = ready.iter().flat_map(|p| self.lateness(&p.req)).collect();
        let (keys, reqs): (Vec<String>, Vec<LikelihoodRequest>) =
            ready.into_iter().map(|p| (p.key, p.req)).unzip();
        let CoreOptions {
            datasets, context, ..
        } = &self.options;
        let answers = answer_all(
            &self.follower.graph,
            datasets,
            &reqs,
            context,
            &mut self.cache,
        );
        for ((key, req), answered) in keys.into_iter().zip(&reqs).zip(answers) {
            out.push(match answered {
                Ok(reply) => Output::Reply(reply),
                // E.g. a target the dataset does not know.
                Err(e) => Note::reject(
                    key,
                    Rejection::invalid(format!("request of task {:?}", req.task_id), e),
                )
                .into(),
            });
        }
        out
    }

    /// When [`Self::on_timer`] and [`Self::answer_ready`] have something to do by the time
    /// alone: a request's image wait or deadline, or the next snapshot query; `None` when
    /// only an event can.
    pub fn next_deadline(&self) -> Option<Now> {
        let resync = (self.asked.is_none() && (self.announced.is_some() || self.behind()))
            .then(|| self.last_resync + RESYNC_EVERY);
        self.pending
            .iter()
            .map(|p| p.wakes_at(&self.follower))
            .chain(resync)
            .min()
    }

    fn ask(&mut self, asked: Asked) -> Vec<Output> {
        self.asked = Some(asked);
        vec![Output::QuerySnapshot]
    }

    /// Replaces the graph by `snapshot` if it is sound and welcome; says whether it did. One
    /// that fails its content checks is refused and counted like any other message.
    fn take(
        &mut self,
        snapshot: Option<GraphSnapshot>,
        older_ok: bool,
        out: &mut Vec<Output>,
    ) -> bool {
        let Some(snapshot) = snapshot else {
            return false;
        };
        if let Err(e) = snapshot.validate() {
            let key = self.options.snapshot_key.clone();
            out.push(Note::reject(key, Rejection::Invalid(e)).into());
            return false;
        }
        match self.follower.take_snapshot(&snapshot, older_ok) {
            Ok(took) => took,
            Err(e) => {
                out.push(Note::warn(format!("unusable snapshot: {e}")).into());
                false
            }
        }
    }

    /// Whether a request waits for a version the graph is not at.
    fn behind(&self) -> bool {
        let version = self.follower.graph.version();
        self.pending
            .iter()
            .any(|p| p.req.min_graph_version > version)
    }

    /// The counts and log lines of a request answered short of what it asked for.
    fn lateness(&self, req: &LikelihoodRequest) -> Vec<Output> {
        let version = self.follower.graph.version();
        let mut out = Vec::new();
        if !req.images.is_empty() && !self.follower.ready_for(req) {
            out.push(Note::count("answered_without_images").into());
            out.push(
                Note::warn(format!(
                    "fusion did not report the images of task {} request {} in time: \
                     answering on the graph there is",
                    req.task_id, req.request_id
                ))
                .into(),
            );
        }
        if req.min_graph_version > version {
            out.push(Note::count("answered_late").into());
            out.push(
                Note::warn(format!(
                    "answering task {} on an older graph after the timeout (want {}, have \
                     {version})",
                    req.task_id, req.min_graph_version
                ))
                .into(),
            );
        }
        out
    }

    fn figures(&self) -> Output {
        Output::Figures {
            graph_version: self.follower.graph.version(),
            resyncs: self.follower.resyncs,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures::{image, request, split_datasets};
    use crate::model::answer;
    use nalgebra::Point3;
    use sarp_fusion::{FusionConfig, GlobalGraph};
    use sarp_wire::{ImageRef, LikelihoodKind, LocalSceneGraph};

    const REQUESTS: &str = "sarp/f/inference/request";
    const DELTAS: &str = "sarp/f/graph/delta";

    fn ms(n: u64) -> Now {
        Duration::from_millis(n)
    }

    fn options() -> CoreOptions {
        CoreOptions {
            datasets: split_datasets(),
            context: ContextOptions::paper(),
            request_timeout: ms(3000),
            snapshot_key: "sarp/f/graph/snapshot".into(),
        }
    }

    fn leader() -> GlobalGraph {
        GlobalGraph::new(FusionConfig::default()).unwrap()
    }

    /// A core that joined `leader`'s graph at time zero.
    fn joined(leader: &GlobalGraph) -> InferenceCore {
        let mut core = InferenceCore::new(options()).unwrap();
        assert_eq!(core.join(ms(0)), vec![Output::QuerySnapshot]);
        let out = core.on_snapshot(ms(0), Some(leader.snapshot()));
        assert!(
            matches!(out[..], [Output::Note(Note::Log { .. })]),
            "{out:?}"
        );
        core
    }

    /// `robot`'s image `seq`, seeing a Sink at `x` along the floor.
    fn sink(robot: &str, seq: u64, x: f64) -> LocalSceneGraph {
        image(robot, seq, &[("Sink", Point3::new(x, 0.9, 0.0))])
    }

    /// A request for the graph at `version` holding `images`, waiting `images_wait_ms` for them.
    fn wants(version: u64, images: &[(&str, u64)], images_wait_ms: u32) -> LikelihoodRequest {
        LikelihoodRequest {
            min_graph_version: version,
            images: images
                .iter()
                .map(|&(robot, seq)| ImageRef {
                    robot_id: robot.into(),
                    seq,
                })
                .collect(),
            images_wait_ms,
            ..request(LikelihoodKind::Bias)
        }
    }

    /// What the service answers `req` with on `graph`: the library's answer, to the bit.
    fn reply(graph: &GlobalGraph, req: &LikelihoodRequest) -> Output {
        let o = options();
        Output::Reply(answer(graph, &o.datasets, req, &o.context).unwrap())
    }

    fn counted(out: &[Output], name: &str) -> usize {
        out.iter()
            .filter(|o| matches!(o, Output::Note(Note::Count { name: n, .. }) if *n == name))
            .count()
    }

    fn figures(graph_version: u64, resyncs: u64) -> Output {
        Output::Figures {
            graph_version,
            resyncs,
        }
    }

    /// A request waits for the graph's version, then for the image it names, and is then
    /// answered as the library answers it on the leader's graph.
    #[test]
    fn a_request_waits_for_its_version_and_images_then_is_answered() {
        let mut leader = leader();
        let mut core = joined(&leader);
        let d1 = leader.fuse(&sink("r1", 1, 0.0)).unwrap();
        // An image with nothing in it changes no version, and is still fused.
        let d2 = leader.fuse(&image("r2", 1, &[])).unwrap();
        assert!(d1.version > 0);
        assert_eq!(d2.version, d1.version);
        let req = wants(d1.version, &[("r2", 1)], 1000);
        assert!(core
            .on_request(ms(10), REQUESTS.into(), req.clone())
            .is_empty());
        assert!(
            core.answer_ready(ms(10)).is_empty(),
            "no graph at its version"
        );
        assert_eq!(
            core.next_deadline(),
            Some(RESYNC_EVERY),
            "ahead of the graph"
        );
        assert_eq!(
            core.on_delta(ms(20), DELTAS, d1.clone()),
            vec![figures(d1.version, 1)]
        );
        assert!(core.answer_ready(ms(20)).is_empty(), "its image is not in");
        assert_eq!(core.next_deadline(), Some(ms(1010)), "its image wait");
        assert_eq!(
            core.on_delta(ms(30), DELTAS, d2),
            vec![figures(d1.version, 1)]
        );
        assert_eq!(core.answer_ready(ms(30)), vec![reply(&leader, &req)]);
        assert_eq!(core.pending(), 0);
        assert_eq!(core.next_deadline(), None);
    }

    /// After its image wait a request at its version is answered without its images; after
    /// its deadline one ahead of the graph is answered on the graph there is; both counted.
    #[test]
    fn a_request_past_its_wait_is_answered_on_the_graph_there_is() {
        let mut leader = leader();
        let mut core = joined(&leader);
        let d1 = leader.fuse(&sink("r1", 1, 0.0)).unwrap();
        core.on_delta(ms(0), DELTAS, d1.clone());
        let ahead = LikelihoodRequest {
            request_id: 1,
            ..wants(d1.version + 5, &[("r1", 9)], 0)
        };
        let at = LikelihoodRequest {
            request_id: 2,
            ..wants(d1.version, &[("r1", 9)], 200)
        };
        core.on_request(ms(0), REQUESTS.into(), ahead.clone());
        core.on_request(ms(0), REQUESTS.into(), at.clone());
        assert!(core.answer_ready(ms(199)).is_empty());
        assert_eq!(core.next_deadline(), Some(ms(200)));
        let out = core.answer_ready(ms(200));
        assert_eq!(counted(&out, "answered_without_images"), 1);
        assert_eq!(counted(&out, "answered_late"), 0);
        assert_eq!(out.last(), Some(&reply(&leader, &at)));
        // Ahead of the graph while no delta comes: the snapshot is asked again.
        assert!(core.on_timer(ms(499)).is_empty());
        assert_eq!(core.on_timer(ms(500)), vec![Output::QuerySnapshot]);
        assert!(core.on_snapshot(ms(500), None).is_empty());
        assert_eq!(core.next_deadline(), Some(ms(1000)));
        assert!(core.answer_ready(ms(2999)).is_empty());
        let out = core.answer_ready(ms(3000));
        assert_eq!(counted(&out, "answered_without_images"), 1);
        assert_eq!(counted(&out, "answered_late"), 1);
        assert_eq!(out.last(), Some(&reply(&leader, &ahead)));
        let Some(Output::Reply(r)) = out.last() else {
            unreachable!()
        };
        assert_eq!(r.graph_version, d1.version);
        assert_eq!(core.next_deadline(), None);
    }

    /// A delta that skips a version is not applied on the graph with the gap: the snapshot is
    /// asked for, and the delta applied after it.
    #[test]
    fn a_delta_that_skips_a_version_re_syncs() {
        let mut leader = leader();
        let mut core = joined(&leader);
        let d1 = leader.fuse(&sink("r1", 1, 0.0)).unwrap();
        let d2 = leader.fuse(&sink("r1", 2, 5.0)).unwrap();
        let at_d2 = leader.snapshot();
        let d3 = leader.fuse(&sink("r1", 3, 10.0)).unwrap();
        assert!(d1.version < d2.version && d2.version < d3.version);
        core.on_delta(ms(0), DELTAS, d1.clone());
        let req = wants(d3.version, &[("r1", 3)], 1000);
        core.on_request(ms(10), REQUESTS.into(), req.clone());
        let out = core.on_delta(ms(20), DELTAS, d3.clone());
        assert!(
            matches!(
                out[..],
                [Output::Note(Note::Log { .. }), Output::QuerySnapshot]
            ),
            "{out:?}"
        );
        assert_eq!(core.follower().graph.version(), d1.version);
        assert!(core.answer_ready(ms(20)).is_empty());
        // Asked for already: no second query while the first is under way.
        assert!(core.on_timer(ms(600)).is_empty());
        assert_eq!(
            core.on_snapshot(ms(600), Some(at_d2)),
            vec![figures(d3.version, 2)]
        );
        assert_eq!(core.answer_ready(ms(600)), vec![reply(&leader, &req)]);
    }

    /// Graph fusion's announcement of an older version (it restarted without some of its
    /// state) re-syncs to its snapshot, asked again until it comes.
    #[test]
    fn an_announcement_of_an_older_version_re_syncs_to_it() {
        let mut leader = leader();
        let mut core = joined(&leader);
        for (seq, x) in [(1, 0.0), (2, 5.0)] {
            let d = leader.fuse(&sink("r1", seq, x)).unwrap();
            core.on_delta(ms(0), DELTAS, d);
        }
        let mut restarted = self::leader();
        restarted.fuse(&sink("r1", 1, 0.0)).unwrap();
        let (have, older) = (leader.version(), restarted.version());
        assert!(older < have);
        let out = core.on_delta(ms(100), DELTAS, GraphDelta::announcement(older));
        assert_eq!(counted(&out, "leader_restarts"), 1);
        assert_eq!(out.last(), Some(&Output::QuerySnapshot));
        // Its queryable is not routed yet: no snapshot.
        assert_eq!(core.on_snapshot(ms(100), None), vec![figures(have, 1)]);
        assert_eq!(core.next_deadline(), Some(RESYNC_EVERY));
        assert_eq!(core.on_timer(ms(500)), vec![Output::QuerySnapshot]);
        assert_eq!(
            core.on_snapshot(ms(500), Some(restarted.snapshot())),
            vec![figures(older, 2)]
        );
        assert_eq!(core.follower().graph.version(), older);
        assert_eq!(core.next_deadline(), None);
        assert!(core.on_timer(ms(5000)).is_empty());
    }

    /// A snapshot older than the graph replaces it only after such an announcement.
    #[test]
    fn an_older_snapshot_is_refused_after_a_gap() {
        let mut leader = leader();
        let mut core = joined(&leader);
        let before = leader.snapshot();
        let d1 = leader.fuse(&sink("r1", 1, 0.0)).unwrap();
        let _ = leader.fuse(&sink("r1", 2, 5.0)).unwrap();
        let d3 = leader.fuse(&sink("r1", 3, 10.0)).unwrap();
        core.on_delta(ms(0), DELTAS, d1.clone());
        assert_eq!(
            core.on_delta(ms(0), DELTAS, d3).last(),
            Some(&Output::QuerySnapshot)
        );
        assert_eq!(
            core.on_snapshot(ms(0), Some(before)),
            vec![figures(d1.version, 1)]
        );
    }

    /// The queue of waiting requests is bounded: beyond it a request is refused as overloaded.
    #[test]
    fn the_request_queue_is_bounded() {
        let mut core = InferenceCore::new(options()).unwrap();
        for i in 0..MAX_PENDING_REQUESTS {
            let req = LikelihoodRequest {
                request_id: i as u64,
                ..wants(1, &[], 0)
            };
            assert!(core.on_request(ms(0), REQUESTS.into(), req).is_empty());
        }
        let full = Rejection::Overloaded("the request queue");
        assert_eq!(core.admits_request(), Err(full.clone()));
        assert_eq!(
            core.on_request(ms(0), REQUESTS.into(), wants(1, &[], 0)),
            vec![Output::Note(Note::reject(REQUESTS, full))]
        );
        assert_eq!(core.pending(), MAX_PENDING_REQUESTS);
    }
}
