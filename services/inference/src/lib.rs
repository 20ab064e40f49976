//! Inference: the context model of SARP as a service.
//!
//! It holds the scene-graph datasets ([`Datasets`]: one `D` for the bias on detection, one for
//! the context prior; built from the training floor plans, read from a JSONL file, or Visual
//! Genome's counts), follows the global scene graph (a snapshot at start, so a late joiner catches
//! up, then every delta; a delta that does not follow its version means some were missed, and
//! it re-queries the snapshot; so does graph fusion's announcement of another version after a
//! restart, also of an older one), and answers [`LikelihoodRequest`]s with `lambda(l) = pr(Q = 1 |
//! labels near waypoint l)` once its graph is at least at the requested version and holds the
//! images the request names (each delta names the image that caused it; a policy asks as soon
//! as a round's observations are in, so its request waits here for fusion's delta rather than
//! the policy waiting for it first). Requests that come early wait in a queue; after their
//! image wait, or at the latest after a timeout, they are answered on the graph it has, and the
//! reply says which version that was. Before it answers, the service takes every delta and
//! request already queued, so the requests a burst of deltas made ready (several tasks' rounds
//! at once) are answered together, on as many threads as there are cores ([`answer_all`]).
//!
//! The Markov network is built afresh for each request from the graph's labels and relations
//! (CALC phi on `D`) by `sarp_context::context_lambda`, so two services with equal graphs, and
//! the evaluation with the same images, give bit-identical answers however they got there.

use sarp_bus::service::ServiceContext;
use sarp_bus::BusError;
use sarp_context::{
    context_lambda, context_prior, ContextData, ContextOptions, CooccurrenceCounts, InferenceError,
};
use sarp_fusion::{Followed, FusedImages, FusionConfig, FusionError, GlobalGraph};
use sarp_wire::{
    GraphDelta, LikelihoodKind, LikelihoodReply, LikelihoodRequest, Rejection, Validate,
};

/// Most requests waiting for their graph version: a policy has one outstanding per task; more
/// than this is a flood, refused as `overloaded`.
pub const MAX_PENDING_REQUESTS: usize = 1_024;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The counts inference reads, one per question: the bias on detection (`lambda`, from
/// Algorithm 1) ranks the waypoints of a room from the relations the target took part in;
/// the context prior (`lambda0`) ranks the rooms of a building from the labels already
/// known. Each dataset was chosen on the training floor plans for its job
/// (`docs/results.md`): Visual Genome's counts for the bias, the training views for the prior.
#[derive(Debug, Clone)]
pub struct Datasets {
    pub bias: Arc<ContextData>,
    pub prior: Arc<ContextData>,
}

/// One dataset for both questions (tests, a single `--dataset FILE`).
impl From<Arc<ContextData>> for Datasets {
    fn from(d: Arc<ContextData>) -> Self {
        Self {
            bias: d.clone(),
            prior: d,
        }
    }
}

/// Settings of the inference service (`--service-config`).
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InferenceSettings {
    /// How long a request may wait for its graph version (ms).
    pub request_timeout_ms: u64,
    /// How long one snapshot query may take (ms).
    pub snapshot_timeout_ms: u64,
    /// The Markov network: `paper` (Algorithm 1: the local graphs' relations) or `star`.
    pub network: String,
    /// The potentials: `conditional`, `joint` or `literal` (`docs/design.md` §5).
    pub potentials: String,
}

impl InferenceSettings {
    /// The context options these settings name.
    pub fn context(&self) -> Result<ContextOptions, String> {
        Ok(ContextOptions {
            topology: self.network.parse()?,
            potentials: self.potentials.parse()?,
            ..ContextOptions::paper()
        })
    }
}

impl Default for InferenceSettings {
    fn default() -> Self {
        Self {
            request_timeout_ms: 3000,
            snapshot_timeout_ms: 2000,
            network: "paper".into(),
            potentials: "conditional".into(),
        }
    }
}

/// `lambda` (or the context prior `lambda0`) for a request on a graph, by the one function the
/// evaluation calls too (`sarp_context::context_lambda`, `sarp_context::context_prior`): the
/// same graph gives the same vector to the last bit.
pub fn answer(
    graph: &GlobalGraph,
    datasets: &Datasets,
    req: &LikelihoodRequest,
    options: &ContextOptions,
) -> Result<LikelihoodReply, InferenceError> {
    let locations: Vec<Vec<String>> = req
        .waypoints
        .iter()
        .map(|p| graph.labels_near(p, req.radius_m))
        .collect();
    let (values, converged, iterations) = match req.kind {
        LikelihoodKind::Bias => {
            let lambda = context_lambda(
                &*datasets.bias,
                &req.target,
                &graph.labels(),
                &graph.triplets(),
                &locations,
                options,
            )?;
            (lambda.values, lambda.converged, lambda.iterations)
        }
        // The context prior is a closed-form naive-Bayes posterior: no BP iterations.
        LikelihoodKind::Prior => (
            context_prior(&*datasets.prior, &req.target, &locations),
            true,
            0,
        ),
    };
    Ok(LikelihoodReply {
        task_id: req.task_id.clone(),
        request_id: req.request_id,
        graph_version: graph.version(),
        lambda: values,
        converged,
        iterations: iterations as u32,
    })
}

/// A graph that follows fusion's deltas and re-syncs by snapshot.
pub struct Follower {
    pub graph: GlobalGraph,
    /// The images whose deltas the graph holds (a snapshot names none: after a re-sync a
    /// request waits for the images of later deltas, or its image wait).
    pub images: FusedImages,
    pub resyncs: u64,
}

impl Follower {
    pub fn new() -> Result<Self, FusionError> {
        Ok(Self {
            graph: GlobalGraph::new(FusionConfig::default())?,
            images: FusedImages::default(),
            resyncs: 0,
        })
    }

    /// Applies a delta, or says that a snapshot is needed (`sarp_fusion::GlobalGraph::follow`).
    pub fn apply(&mut self, d: &GraphDelta) -> Result<Followed, FusionError> {
        let followed = self.graph.follow(d)?;
        self.note(d);
        Ok(followed)
    }

    /// Notes `d`'s image as fused if the graph is now at least at `d`'s version.
    fn note(&mut self, d: &GraphDelta) {
        if self.graph.version() >= d.version {
            self.images.record_delta(d);
        }
    }

    /// Whether a request can be answered now: the graph is at its version and holds its
    /// images.
    pub fn ready_for(&self, req: &LikelihoodRequest) -> bool {
        req.min_graph_version <= self.graph.version()
            && req
                .images
                .iter()
                .all(|i| self.images.holds(&i.robot_id, i.seq))
    }

    /// Replaces the graph by the leader's snapshot: a newer one, or with `older_ok` (the leader
    /// restarted at an older version) any one.
    /// A snapshot that fails its content checks (`sarp_wire::Validate`) is refused and counted
    /// like any other message.
    async fn resync(
        &mut self,
        ctx: &ServiceContext,
        timeout: Duration,
        older_ok: bool,
    ) -> Result<bool, BusError> {
        if let Some(env) = ctx.bus.query_snapshot(timeout).await? {
            if let Err(e) = env.body.validate() {
                ctx.counters
                    .reject(&ctx.bus.keys().graph_snapshot(), &Rejection::Invalid(e));
                return Ok(false);
            }
            if older_ok || env.body.version >= self.graph.version() {
                match GlobalGraph::from_snapshot(&env.body, FusionConfig::default()) {
                    Ok(g) => {
                        self.graph = g;
                        self.resyncs += 1;
                        return Ok(true);
                    }
                    Err(e) => tracing::warn!("unusable snapshot: {e}"),
                }
            }
        }
        Ok(false)
    }
}

/// At most this many queued messages are taken after one before the ready requests are
/// answered (a flood cannot hold the answers back for long).
const DRAIN_AT_ONCE: usize = 256;

/// Answers of `reqs` on one graph, in order, computed on up to as many threads as the machine
/// has cores (each answer is a pure function of the graph and its request: the threads change
/// when an answer is ready, not what it is).
pub fn answer_all(
    graph: &GlobalGraph,
    datasets: &Datasets,
    reqs: &[LikelihoodRequest],
    options: &ContextOptions,
) -> Vec<Result<LikelihoodReply, InferenceError>> {
    let one_by_one = || {
        reqs.iter()
            .map(|r| answer(graph, datasets, r, options))
            .collect()
    };
    // Asked only when there is more than one: on Linux it reads the cgroup's CPU quota.
    if reqs.len() <= 1 {
        return one_by_one();
    }
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(reqs.len());
    if threads <= 1 {
        return one_by_one();
    }
    let per_thread = reqs.len().div_ceil(threads);
    std::thread::scope(|scope| {
        let chunks: Vec<_> = reqs
            .chunks(per_thread)
            .map(|chunk| {
                scope.spawn(move || {
                    chunk
                        .iter()
                        .map(|r| answer(graph, datasets, r, options))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        chunks
            .into_iter()
            .flat_map(|h| match h.join() {
                Ok(answers) => answers,
                Err(panic) => std::panic::resume_unwind(panic),
            })
            .collect()
    })
}

/// Applies one delta from fusion, re-syncing by snapshot on a gap or a restarted leader.
async fn on_delta(
    ctx: &ServiceContext,
    follower: &mut Follower,
    announced: &mut Option<bool>,
    snapshot_timeout: Duration,
    msg: Result<sarp_bus::Received<GraphDelta>, sarp_wire::DecodeError>,
) -> Result<(), BusError> {
    let Some(r) = ctx.counters.admit(msg) else {
        return Ok(());
    };
    let env = r.envelope;
    match follower.apply(&env.body) {
        Ok(Followed::Applied) => *announced = None,
        Ok(Followed::AlreadyHad) => {}
        Ok(Followed::Resync { leader_behind }) if env.body.is_announcement() => {
            tracing::warn!(
                have = follower.graph.version(),
                leader = env.body.version,
                leader_behind,
                "graph fusion restarted at another version, re-querying the snapshot"
            );
            ctx.counters.add_extra("leader_restarts", 1.0);
            // A restarted fusion's queryable may not be routed yet when its announcement
            // arrives: an empty answer is asked again by the service loop.
            if !follower
                .resync(ctx, snapshot_timeout, leader_behind)
                .await?
            {
                *announced = Some(leader_behind);
            }
        }
        Ok(Followed::Resync { .. }) => {
            tracing::warn!(
                have = follower.graph.version(),
                base = env.body.base_version,
                "delta gap, re-querying the snapshot"
            );
            follower.resync(ctx, snapshot_timeout, false).await?;
            if follower.apply(&env.body).is_err() {
                // The snapshot may hold the delta already.
                follower.note(&env.body);
            }
        }
        Err(e) => ctx
            .counters
            .reject(&r.key, &Rejection::invalid("graph delta", e)),
    }
    ctx.counters
        .set_extra("graph_version", follower.graph.version() as f64);
    ctx.counters.set_extra("resyncs", follower.resyncs as f64);
    Ok(())
}

/// Queues one request until its graph is there.
fn on_request(
    ctx: &ServiceContext,
    pending: &mut Vec<Pending>,
    request_timeout: Duration,
    msg: Result<sarp_bus::Received<LikelihoodRequest>, sarp_wire::DecodeError>,
) {
    // A flood of requests cannot grow the queue: beyond its bound they are refused.
    let full = pending.len() >= MAX_PENDING_REQUESTS;
    let Some(r) = ctx.counters.admit_with(msg, |_| {
        if full {
            Err(Rejection::Overloaded("the request queue"))
        } else {
            Ok(())
        }
    }) else {
        return;
    };
    let now = Instant::now();
    let images_wait = Duration::from_millis(u64::from(r.envelope.body.images_wait_ms));
    pending.push(Pending {
        images_by: now + images_wait.min(request_timeout),
        deadline: now + request_timeout,
        req: r.envelope.body,
    });
}

/// A request waiting for its graph.
struct Pending {
    req: LikelihoodRequest,
    /// Until when it waits for its images.
    images_by: Instant,
    /// Until when it waits at all.
    deadline: Instant,
}

impl Pending {
    /// Whether to answer it now: its graph is there; or its image wait is over and the graph
    /// is at its version; or its time is up.
    fn due(&self, follower: &Follower, now: Instant) -> bool {
        follower.ready_for(&self.req)
            || (self.req.min_graph_version <= follower.graph.version() && self.images_by <= now)
            || self.deadline <= now
    }
}

/// Why the inference service stopped.
#[derive(Debug, thiserror::Error)]
pub enum InferenceServiceError {
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error("the follower graph: {0}")]
    Graph(#[from] FusionError),
    #[error("inference settings: {0}")]
    Settings(String),
}

/// Runs inference until the shutdown fires.
pub async fn run(
    ctx: ServiceContext,
    datasets: impl Into<Datasets>,
    settings: InferenceSettings,
) -> Result<(), InferenceServiceError> {
    let datasets: Datasets = datasets.into();
    let context = settings
        .context()
        .map_err(InferenceServiceError::Settings)?;
    let bus = ctx.bus.clone();
    let keys = bus.keys().clone();
    let snapshot_timeout = Duration::from_millis(settings.snapshot_timeout_ms);
    let request_timeout = Duration::from_millis(settings.request_timeout_ms);
    // Subscribe before the snapshot, so no delta falls between the two.
    let deltas = bus.subscribe::<GraphDelta>(&keys.graph_delta()).await?;
    let requests = bus
        .subscribe::<LikelihoodRequest>(&keys.likelihood_requests())
        .await?;
    let presence = ctx.announce().await?;
    let mut follower = Follower::new()?;
    // A query sent before the session has a link goes nowhere and returns at once.
    bus.wait_for_link(snapshot_timeout).await;
    let mut last_resync = Instant::now();
    // After a restarted fusion's announcement, until its snapshot is in: whether an older
    // snapshot is welcome (the leader came back behind us).
    let mut announced: Option<bool> = None;
    if follower.resync(&ctx, snapshot_timeout, false).await? {
        tracing::info!(
            version = follower.graph.version(),
            "joined the graph by snapshot"
        );
    }
    let mut pending: Vec<Pending> = Vec::new();
    let mut tick = tokio::time::interval(Duration::from_millis(50));
    tracing::info!(
        dataset = datasets.bias.source().as_str(),
        images = datasets.bias.total_images(),
        prior_dataset = datasets.prior.source().as_str(),
        prior_images = datasets.prior.total_images(),
        network = context.topology.as_str(),
        potentials = context.potentials.as_str(),
        "inference up"
    );
    loop {
        tokio::select! {
            msg = deltas.recv() => {
                let Ok(msg) = msg else { break };
                on_delta(&ctx, &mut follower, &mut announced, snapshot_timeout, msg).await?;
            }
            msg = requests.recv() => {
                let Ok(msg) = msg else { break };
                on_request(&ctx, &mut pending, request_timeout, msg);
            }
            _ = tick.tick() => {}
            _ = ctx.shutdown.wait() => break,
        }
        // Whatever else came meanwhile, before answering: the requests that a burst of deltas
        // (several tasks' rounds at once) made ready are then answered together.
        for _ in 0..DRAIN_AT_ONCE {
            let delta = deltas.try_recv();
            let request = requests.try_recv();
            if delta.is_none() && request.is_none() {
                break;
            }
            if let Some(msg) = delta {
                on_delta(&ctx, &mut follower, &mut announced, snapshot_timeout, msg).await?;
            }
            if let Some(msg) = request {
                on_request(&ctx, &mut pending, request_timeout, msg);
            }
        }
        // An announced restart whose snapshot did not come: ask again, at most twice a second.
        if let Some(older_ok) = announced {
            if last_resync.elapsed() > Duration::from_millis(500) {
                last_resync = Instant::now();
                if follower.resync(&ctx, snapshot_timeout, older_ok).await? {
                    announced = None;
                    ctx.counters
                        .set_extra("graph_version", follower.graph.version() as f64);
                    ctx.counters.set_extra("resyncs", follower.resyncs as f64);
                }
            }
        }
        // Requests ahead of our graph while no delta comes: we may have missed the snapshot
        // or deltas; ask again, at most twice a second.
        if pending
            .iter()
            .any(|p| p.req.min_graph_version > follower.graph.version())
            && last_resync.elapsed() > Duration::from_millis(500)
        {
            last_resync = Instant::now();
            follower.resync(&ctx, snapshot_timeout, false).await?;
        }
        let now = Instant::now();
        let version = follower.graph.version();
        let (ready, waiting): (Vec<_>, Vec<_>) =
            pending.drain(..).partition(|p| p.due(&follower, now));
        pending = waiting;
        let ready: Vec<LikelihoodRequest> = ready.into_iter().map(|p| p.req).collect();
        for req in &ready {
            if !req.images.is_empty() && !follower.ready_for(req) {
                ctx.counters.add_extra("answered_without_images", 1.0);
                tracing::warn!(
                    task = req.task_id,
                    request = req.request_id,
                    "fusion did not report the request's images in time: answering on the graph there is"
                );
            }
            if req.min_graph_version > version {
                ctx.counters.add_extra("answered_late", 1.0);
                tracing::warn!(
                    task = req.task_id,
                    want = req.min_graph_version,
                    have = version,
                    "answering on an older graph after the timeout"
                );
            }
        }
        for (req, answered) in
            ready
                .iter()
                .zip(answer_all(&follower.graph, &datasets, &ready, &context))
        {
            match answered {
                Ok(reply) => match bus.put(&keys.likelihood_replies(), reply).await {
                    Ok(_) => ctx.counters.published(),
                    Err(e) => tracing::warn!("cannot publish a reply: {e}"),
                },
                // E.g. a target the dataset does not know.
                Err(e) => ctx.counters.reject(
                    &keys.likelihood_requests(),
                    &Rejection::invalid(format!("request of task {:?}", req.task_id), e),
                ),
            }
        }
    }
    // The last status goes out before the token goes.
    presence.close().await;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, Point3};
    use sarp_wire::{Detection, LocalSceneGraph};

    /// A views dataset in which `target` is seen with `with` in every image that has it.
    fn dataset(target: &str, with: &str, other: &str) -> Arc<ContextData> {
        let mut d = sarp_context::SceneGraphDataset::new();
        for i in 0..40 {
            let labels: Vec<String> = if i % 4 == 0 {
                vec![target.into(), with.into()]
            } else if i % 2 == 0 {
                vec![other.into()]
            } else {
                vec![with.into(), other.into()]
            };
            d.push_image(&labels, &[]).unwrap();
        }
        Arc::new(ContextData::Views(d))
    }

    /// A graph holding a Sink at (0, 0, 0) and a Toilet at (10, 0, 0).
    fn graph() -> GlobalGraph {
        let pose = Isometry3::translation(0.0, 1.5, 0.0);
        let det = |label: &str, p: Point3<f64>| Detection {
            label: label.into(),
            score: 0.9,
            bbox_xyxy: [0.0; 4],
            centroid_camera: pose.inverse_transform_point(&p),
        };
        let mut g = GlobalGraph::new(FusionConfig::default()).unwrap();
        g.fuse(&LocalSceneGraph {
            robot_id: "r".into(),
            seq: 0,
            stamp_ns: 0,
            pose,
            detections: vec![
                det("Sink", Point3::new(0.0, 0.9, 0.0)),
                det("Toilet", Point3::new(10.0, 0.9, 0.0)),
            ],
            relations: vec![],
        })
        .unwrap();
        g
    }

    fn request(kind: LikelihoodKind) -> LikelihoodRequest {
        LikelihoodRequest {
            task_id: "t".into(),
            kind,
            request_id: 1,
            target: "Apple".into(),
            min_graph_version: 0,
            waypoints: vec![Point3::new(0.0, 0.0, 0.0), Point3::new(10.0, 0.0, 0.0)],
            radius_m: 1.5,
            images: vec![],
            images_wait_ms: 0,
        }
    }

    /// Datasets in which an Apple goes with Toilets for the bias and with Sinks for the prior.
    fn split_datasets() -> Datasets {
        Datasets {
            bias: dataset("Apple", "Toilet", "Sink"),
            prior: dataset("Apple", "Sink", "Toilet"),
        }
    }

    /// Answered together on several threads, requests get the answers they get one by one,
    /// in their order.
    #[test]
    fn answers_together_are_the_answers_one_by_one_in_order() {
        let datasets = split_datasets();
        let g = graph();
        let options = ContextOptions::paper();
        let reqs: Vec<LikelihoodRequest> = (0..7)
            .map(|i| LikelihoodRequest {
                request_id: i,
                ..request(if i % 2 == 0 {
                    LikelihoodKind::Bias
                } else {
                    LikelihoodKind::Prior
                })
            })
            .collect();
        let together = answer_all(&g, &datasets, &reqs, &options);
        assert_eq!(together.len(), reqs.len());
        for (req, got) in reqs.iter().zip(together) {
            let alone = answer(&g, &datasets, req, &options).unwrap();
            assert_eq!(got.unwrap(), alone);
        }
        assert!(answer_all(&g, &datasets, &[], &options).is_empty());
    }

    /// A request naming an image waits until the follower applied that image's delta (or a
    /// later image of its robot), not merely until its graph version.
    #[test]
    fn a_request_is_ready_once_its_images_are_fused() {
        let mut leader = GlobalGraph::new(FusionConfig::default()).unwrap();
        let image = |robot: &str, seq| LocalSceneGraph {
            robot_id: robot.into(),
            seq,
            stamp_ns: 0,
            pose: Isometry3::identity(),
            detections: vec![],
            relations: vec![],
        };
        let mut follower = Follower::new().unwrap();
        let mut req = request(LikelihoodKind::Bias);
        req.images = vec![sarp_wire::ImageRef {
            robot_id: "r1".into(),
            seq: 4,
        }];
        assert!(!follower.ready_for(&req));
        // An image with nothing in it changes no version, and is still fused.
        follower
            .apply(&leader.fuse(&image("r2", 4)).unwrap())
            .unwrap();
        assert!(!follower.ready_for(&req), "another robot's image");
        follower
            .apply(&leader.fuse(&image("r1", 3)).unwrap())
            .unwrap();
        assert!(!follower.ready_for(&req), "an earlier image of the robot");
        follower
            .apply(&leader.fuse(&image("r1", 5)).unwrap())
            .unwrap();
        assert!(
            follower.ready_for(&req),
            "a later image holds the earlier ones"
        );
        req.min_graph_version = follower.graph.version() + 1;
        assert!(!follower.ready_for(&req), "and the version still counts");
    }

    /// The prior reads the prior's dataset and the bias the bias's: with an Apple that goes
    /// with Sinks in one and with Toilets in the other, the prior's heavier waypoint is the
    /// one its own dataset points to, whatever the bias's dataset says.
    #[test]
    fn the_prior_and_the_bias_each_read_their_own_dataset() {
        let datasets = split_datasets();
        let g = graph();
        let options = ContextOptions::paper();
        let prior = answer(&g, &datasets, &request(LikelihoodKind::Prior), &options).unwrap();
        assert_eq!(
            prior.lambda,
            context_prior(
                &*datasets.prior,
                "Apple",
                &[vec!["Sink".into()], vec!["Toilet".into()]]
            )
        );
        assert!(prior.lambda[0] > prior.lambda[1], "{:?}", prior.lambda);
        let swapped = Datasets {
            bias: datasets.prior.clone(),
            prior: datasets.bias.clone(),
        };
        let other = answer(&g, &swapped, &request(LikelihoodKind::Prior), &options).unwrap();
        assert!(other.lambda[1] > other.lambda[0], "{:?}", other.lambda);
        // The bias is unchanged by the prior's dataset.
        let bias = answer(&g, &datasets, &request(LikelihoodKind::Bias), &options).unwrap();
        let same_bias = Datasets {
            bias: datasets.bias.clone(),
            prior: datasets.bias.clone(),
        };
        let bias2 = answer(&g, &same_bias, &request(LikelihoodKind::Bias), &options).unwrap();
        assert_eq!(bias.lambda, bias2.lambda);
    }
}
