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

use sarp_bus::service::ServiceContext;
use sarp_bus::{BusError, ErrorChain};
use sarp_fusion::{FusionConfig, FusionError, GlobalGraph, MissForgetting};
use sarp_store::{GraphStore, StoreError, StoreOptions};
use sarp_wire::{GraphDelta, GraphSnapshot, LocalSceneGraph, Rejection};
use std::path::PathBuf;

/// Snapshot queries answered per second by default (and as a burst): a follower asks once
/// when it starts or misses a delta, `sarp graph show` once; a peer asking in a loop would
/// otherwise keep fusion encoding its whole graph instead of fusing.
pub const DEFAULT_SNAPSHOT_QUERIES_PER_S: f64 = 20.0;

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

/// Settings of the fusion service (`--service-config`).
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FusionSettings {
    pub cell_size_m: f64,
    pub match_radius_m: f64,
    pub min_score: f32,
    /// Forget an instance seen once after this many more fused images that did not match it
    /// (`null`: keep everything). See `sarp_fusion::FusionConfig::forget_after_images`.
    pub forget_after_images: Option<u64>,
    /// The camera's floor-plane range for forgetting by misses (`null`: count no misses). See
    /// `sarp_fusion::MissForgetting` for it and the four below.
    pub view_range_m: Option<f64>,
    pub view_edge_margin_m: f64,
    pub real_hit_rate: f64,
    pub false_hit_rate: f64,
    pub miss_evidence: f64,
    /// Where the graph is kept across restarts (`--state-dir` overrides it); `None`: memory only.
    pub state_dir: Option<PathBuf>,
    /// Deltas between two snapshots of the state directory.
    pub snapshot_every: u64,
    /// Sync each stored delta to the disk (survives a power cut; `kill -9` needs no sync).
    pub fsync: bool,
    /// Snapshot queries answered per second (and at once); a query over it gets no answer
    /// and is counted (`rejected.overloaded`).
    pub snapshot_queries_per_s: f64,
}

impl Default for FusionSettings {
    fn default() -> Self {
        let c = FusionConfig::default();
        let s = StoreOptions::default();
        let m = c.misses.clone().unwrap_or_default();
        Self {
            cell_size_m: c.cell_size_m,
            match_radius_m: c.match_radius_m,
            min_score: c.min_score,
            forget_after_images: c.forget_after_images,
            view_range_m: c.misses.as_ref().map(|m| m.view_range_m),
            view_edge_margin_m: m.edge_margin_m,
            real_hit_rate: m.real_hit_rate,
            false_hit_rate: m.false_hit_rate,
            miss_evidence: m.evidence,
            state_dir: None,
            snapshot_every: s.snapshot_every,
            fsync: s.fsync,
            snapshot_queries_per_s: DEFAULT_SNAPSHOT_QUERIES_PER_S,
        }
    }
}

impl FusionSettings {
    pub fn config(&self) -> FusionConfig {
        FusionConfig {
            cell_size_m: self.cell_size_m,
            match_radius_m: self.match_radius_m,
            min_score: self.min_score,
            forget_after_images: self.forget_after_images,
            misses: self.view_range_m.map(|view_range_m| MissForgetting {
                view_range_m,
                edge_margin_m: self.view_edge_margin_m,
                real_hit_rate: self.real_hit_rate,
                false_hit_rate: self.false_hit_rate,
                evidence: self.miss_evidence,
            }),
        }
    }

    pub fn store_options(&self) -> StoreOptions {
        StoreOptions {
            snapshot_every: self.snapshot_every,
            fsync: self.fsync,
        }
    }
}

/// The graph to start from: restored from the state directory, or empty.
fn start(
    ctx: &ServiceContext,
    settings: &FusionSettings,
) -> Result<(GlobalGraph, Option<GraphStore>), FusionServiceError> {
    let Some(dir) = &settings.state_dir else {
        let graph = GlobalGraph::new(settings.config()).map_err(FusionServiceError::Settings)?;
        return Ok((graph, None));
    };
    // Check the settings first, so a bad one is named as such rather than as a store error.
    GlobalGraph::new(settings.config()).map_err(FusionServiceError::Settings)?;
    let started = std::time::Instant::now();
    let (store, graph, rec) = GraphStore::open(dir, settings.config(), settings.store_options())
        .map_err(FusionServiceError::Store)?;
    if let Some(cut) = &rec.cut {
        tracing::warn!(dir = %dir.display(), "graph state: {cut}");
        ctx.counters
            .set_extra("log_tail_cut_bytes", cut.dropped_bytes as f64);
    }
    ctx.counters
        .set_extra("log_tail_cut", f64::from(u8::from(rec.cut.is_some())));
    ctx.counters
        .set_extra("restored_version", rec.version as f64);
    tracing::info!(
        dir = %dir.display(),
        version = rec.version,
        instances = rec.instances,
        snapshot = ?rec.snapshot_version,
        replayed = rec.replayed,
        snapshot_bytes = rec.snapshot_bytes,
        log_bytes = rec.log_bytes,
        ms = started.elapsed().as_secs_f64() * 1e3,
        "graph restored"
    );
    Ok((graph, Some(store)))
}

/// Runs fusion until the shutdown fires; returns the final graph.
pub async fn run(
    ctx: ServiceContext,
    settings: FusionSettings,
) -> Result<GlobalGraph, FusionServiceError> {
    let bus = ctx.bus.clone();
    let keys = bus.keys().clone();
    let (mut graph, mut store) = start(&ctx, &settings)?;
    ctx.counters
        .set_extra("graph_version", graph.version() as f64);
    ctx.counters.set_extra("instances", graph.len() as f64);
    let locals = bus
        .subscribe::<LocalSceneGraph>(&keys.local_graph_any())
        .await?;
    let deltas = bus.publisher::<GraphDelta>(&keys.graph_delta()).await?;
    let snapshots = bus
        .queryable::<GraphSnapshot>(&keys.graph_snapshot())
        .await?;
    if !(settings.snapshot_queries_per_s.is_finite() && settings.snapshot_queries_per_s >= 1.0) {
        return Err(FusionServiceError::Settings(FusionError::BadConfig(
            format!(
                "snapshot_queries_per_s {} must be at least 1",
                settings.snapshot_queries_per_s
            ),
        )));
    }
    let mut budget = QueryBudget::new(settings.snapshot_queries_per_s);
    let clock = std::time::Instant::now();
    let presence = ctx.announce().await?;
    if store.is_some() {
        // Followers at another version re-sync by snapshot (the queryable is up already). A
        // put before any subscriber is known goes nowhere: wait a little for one.
        deltas.wait_for_subscribers(ANNOUNCE_WAIT).await;
        match deltas.put(GraphDelta::announcement(graph.version())).await {
            Ok(_) => ctx.counters.published(),
            Err(e) => tracing::warn!("cannot announce the graph: {}", ErrorChain(&e)),
        }
    }
    tracing::info!(
        version = graph.version(),
        instances = graph.len(),
        "graph fusion up"
    );
    let mut failure = None;
    loop {
        tokio::select! {
            msg = locals.recv() => {
                let Ok(msg) = msg else { break };
                // Decoding, the key (a robot's image comes on its own key: one naming another
                // robot is refused) and stale sequence numbers: `Counters::admit`.
                let Some(received) = ctx.counters.admit(msg) else { continue };
                let env = &received.envelope;
                match graph.fuse(&env.body) {
                    Ok(delta) => {
                        // Write-ahead: stored before it is published.
                        if let Some(store) = store.as_mut() {
                            match store.record(&delta, &graph) {
                                Ok(snapshot) => {
                                    if snapshot {
                                        ctx.counters.add_extra("snapshots_written", 1.0);
                                    }
                                    ctx.counters.set_extra("log_bytes", store.log_bytes() as f64);
                                }
                                Err(e) => {
                                    tracing::error!("cannot store delta {}: {}", delta.version, ErrorChain(&e));
                                    failure = Some(FusionServiceError::Store(e));
                                    break;
                                }
                            }
                        }
                        match deltas.put(delta).await {
                            Ok(_) => ctx.counters.published(),
                            Err(e) => tracing::warn!("cannot publish a delta: {}", ErrorChain(&e)),
                        }
                        ctx.counters.set_extra("graph_version", graph.version() as f64);
                        ctx.counters.set_extra("instances", graph.len() as f64);
                        ctx.counters.set_extra("relations", graph.relation_count() as f64);
                        ctx.counters.set_extra("forgotten", graph.forgotten() as f64);
                        ctx.counters.set_extra(
                            "forgotten_by_misses",
                            graph.forgotten_by_misses() as f64,
                        );
                    }
                    Err(e) => ctx.counters.reject(&received.key, &Rejection::invalid("local graph", e)),
                }
            }
            query = snapshots.recv() => {
                let Ok(query) = query else { break };
                if !budget.take(clock.elapsed().as_secs_f64()) {
                    // Dropped unanswered: the querier gets no reply at once, not a timeout.
                    ctx.counters.reject(
                        snapshots.key(),
                        &Rejection::Overloaded("the snapshot query budget"),
                    );
                    continue;
                }
                // The selector's parameters are not read: any query gets the whole graph.
                match snapshots.reply(&query, graph.snapshot()).await {
                    Ok(_) => ctx.counters.add_extra("snapshots_served", 1.0),
                    Err(e) => tracing::warn!("cannot reply to a snapshot query: {}", ErrorChain(&e)),
                }
            }
            _ = ctx.shutdown.wait() => break,
        }
    }
    presence.close().await;
    match failure {
        Some(e) => Err(e),
        None => Ok(graph),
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
