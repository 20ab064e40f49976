//! Graph fusion: every robot's local scene graphs fused into one global scene graph
//! (`sarp_fusion::GlobalGraph`, instance hashing), its versioned deltas published on
//! `sarp/<fleet>/graph/delta`, and the whole graph served as a snapshot by a queryable on
//! `sarp/<fleet>/graph/snapshot` for late joiners and restarted services (they ask with
//! `sarp_bus::Bus::query_snapshot`).
//!
//! Instances seen once and not again within `forget_after_images` fused images (default
//! 2,000; `null` in the settings or `--forget-after-images off` keeps all) are forgotten: the
//! delta that removes them lists them in `removed`, and the status counts them (`forgotten`).
//! So are instances that the images viewing them keep missing (an existence score; see
//! `sarp_fusion::MissForgetting`; `view_range_m`, `null` or `--view-range-m off` counts no
//! misses), counted in `forgotten` and, of those, `forgotten_by_misses`.
//!
//! Every fused local graph gives one delta, also when nothing changed (`version ==
//! base_version`): followers ignore it, but it tells the policy that the robot's image has been
//! fused, so it can ask inference about a graph that contains it.
//!
//! With a state directory (`--state-dir DIR`, or `state_dir` in the settings) the graph is
//! durable (`sarp_store`): each delta is appended to the directory's log before it is
//! published, and every `snapshot_every` deltas the log is compacted into a snapshot. At start
//! the service restores the graph (a torn or corrupt log tail is cut and reported as a
//! warning and in the status, `log_tail_cut`), logs the restored version and publishes a
//! [`GraphDelta::announcement`] of it, so that followers at another version re-sync by
//! snapshot without a restart of their own. A delta that cannot be stored stops the service
//! (nothing unstored is ever published); `sarp launch` restarts it.
//!
//! The decisions live in [`core`]: [`FusionCore`] owns the graph, its store and the snapshot
//! query budget, and turns each event, with the time, into [`Output`]s. [`run`] is its adapter:
//! it declares the subscription, the delta publisher and the snapshot queryable, passes each
//! admitted local graph and each query to the core with the time of a [`Clock`], and carries
//! out what comes back (publishes, replies, status figures, log lines).

pub mod core;
mod settings;

pub use self::core::{FusionCore, Output, QueryBudget, StoreFailed};
use sarp_bus::bus::{IncomingQuery, TypedPublisher, TypedQueryable, TypedSubscriber};
use sarp_bus::core::Clock;
use sarp_bus::service::ServiceContext;
use sarp_bus::{BusError, ErrorChain};
use sarp_fusion::{FusionError, GlobalGraph};
use sarp_store::StoreError;
use sarp_wire::{GraphDelta, GraphSnapshot, LocalSceneGraph};
pub use settings::{FusionSettings, DEFAULT_SNAPSHOT_QUERIES_PER_S};

/// How long a restored fusion waits for a delta subscriber before it announces its version.
const ANNOUNCE_WAIT: std::time::Duration = std::time::Duration::from_secs(2);

/// Why the fusion service stopped.
#[derive(Debug, thiserror::Error)]
pub enum FusionServiceError {
    /// The settings do not make a fusion configuration.
    #[error("fusion settings")]
    Settings(#[source] FusionError),
    /// The state directory cannot be opened or written.
    #[error("graph state")]
    Store(#[source] StoreError),
    #[error(transparent)]
    Bus(#[from] BusError),
}

/// The bus ends of the service: its subscription, publisher and queryable.
struct Io {
    locals: TypedSubscriber<LocalSceneGraph>,
    deltas: TypedPublisher<GraphDelta>,
    snapshots: TypedQueryable<GraphSnapshot>,
}

impl Io {
    async fn declare(ctx: &ServiceContext) -> Result<Self, BusError> {
        let bus = &ctx.bus;
        let keys = bus.keys();
        Ok(Self {
            locals: bus.subscribe(&keys.local_graph_any()).await?,
            deltas: bus.publisher(&keys.graph_delta()).await?,
            snapshots: bus.queryable(&keys.graph_snapshot()).await?,
        })
    }

    /// Carries out the core's outputs in order; `query` is the snapshot query they answer.
    async fn apply(
        &self,
        ctx: &ServiceContext,
        outputs: Vec<Output>,
        query: Option<&IncomingQuery>,
    ) {
        for output in outputs {
            match output {
                Output::Delta(delta) => match self.deltas.put(delta).await {
                    Ok(_) => ctx.counters.published(),
                    Err(e) => tracing::warn!("cannot publish a delta: {}", ErrorChain(&e)),
                },
                Output::Announce(delta) => {
                    self.deltas.wait_for_subscribers(ANNOUNCE_WAIT).await;
                    match self.deltas.put(delta).await {
                        Ok(_) => ctx.counters.published(),
                        Err(e) => tracing::warn!("cannot announce the graph: {}", ErrorChain(&e)),
                    }
                }
                Output::SnapshotReply(snapshot) => match query {
                    Some(query) => self.reply(ctx, query, snapshot).await,
                    None => tracing::error!("a snapshot reply with no query to answer"),
                },
                Output::Gauge { name, value } => ctx.counters.set_extra(name, value),
                Output::Note(note) => note.record(&ctx.counters),
            }
        }
    }

    async fn reply(&self, ctx: &ServiceContext, query: &IncomingQuery, snapshot: GraphSnapshot) {
        match self.snapshots.reply(query, snapshot).await {
            Ok(_) => ctx.counters.add_extra("snapshots_served", 1.0),
            Err(e) => tracing::warn!("cannot reply to a snapshot query: {}", ErrorChain(&e)),
        }
    }
}

/// Runs fusion until the shutdown fires; returns the final graph.
pub async fn run(
    ctx: ServiceContext,
    settings: FusionSettings,
) -> Result<GlobalGraph, FusionServiceError> {
    // The core reads no clock: how long the restore took is timed here.
    let opening = std::time::Instant::now();
    let (mut core, opened) = FusionCore::open(&settings)?;
    if let Some(dir) = &settings.state_dir {
        let ms = opening.elapsed().as_secs_f64() * 1e3;
        tracing::info!(dir = %dir.display(), ms, "graph state opened");
    }
    let io = Io::declare(&ctx).await?;
    io.apply(&ctx, opened, None).await;
    let clock = Clock::start();
    let presence = ctx.announce().await?;
    // The queryable is up already: a follower the announcement sends to a snapshot gets one.
    io.apply(&ctx, core.start(clock.now()), None).await;
    let failure = loop {
        tokio::select! {
            msg = io.locals.recv() => {
                let Ok(msg) = msg else { break None };
                // Decoding, the key (a robot's image comes on its own key: one naming another
                // robot is refused) and stale sequence numbers: `Counters::admit`.
                let Some(received) = ctx.counters.admit(msg) else { continue };
                match core.on_perception(clock.now(), &received.key, &received.envelope.body) {
                    Ok(outputs) => io.apply(&ctx, outputs, None).await,
                    Err(e) => {
                        tracing::error!("{}", ErrorChain(&e));
                        break Some(FusionServiceError::Store(e.source));
                    }
                }
            }
            query = io.snapshots.recv() => {
                let Ok(query) = query else { break None };
                let outputs = core.on_snapshot_query(clock.now(), io.snapshots.key());
                io.apply(&ctx, outputs, Some(&query)).await;
            }
            _ = ctx.shutdown.wait() => break None,
        }
    };
    presence.close().await;
    match failure {
        Some(e) => Err(e),
        None => Ok(core.into_graph()),
    }
}

#[cfg(test)]
mod tests {
    use super::QueryBudget;

    #[test]
    fn the_snapshot_budget_answers_a_burst_then_its_rate() {
        let mut b = QueryBudget::new(20.0);
        // A burst of 20 at once, then nothing until tokens come back.
        assert_eq!((0..30).filter(|_| b.take(0.0)).count(), 20);
        assert!(!b.take(0.01));
        // 20 a second: 0.5 s gives 10 more (the first was owed 0.2 of a token).
        assert_eq!((0..30).filter(|_| b.take(0.51)).count(), 10);
        // A long pause refills to the burst, no more.
        assert_eq!((0..100).filter(|_| b.take(100.0)).count(), 20);
        // A clock that steps back gives nothing, takes nothing.
        assert!(!b.take(50.0));
        assert_eq!((0..5).filter(|_| b.take(50.1)).count(), 2);
    }
}
