//! Graph fusion: every robot's local scene graphs fused into one global scene graph
//! (`sarp_fusion::GlobalGraph`, instance hashing), its versioned deltas published on
//! `sarp/<fleet>/graph/delta`, and the whole graph served as a snapshot by a queryable on
//! `sarp/<fleet>/graph/snapshot` for late joiners and restarted services (they ask with
//! `sarp_bus::Bus::query_snapshot`).
//!
//! Every fused local graph gives one delta, also when nothing changed (`version ==
//! base_version`): followers ignore it, but it tells the policy that the robot's image has been
//! fused, so it can ask inference about a graph that contains it.

use sarp_bus::service::ServiceContext;
use sarp_bus::{BusError, ErrorChain};
use sarp_fusion::{FusionConfig, FusionError, GlobalGraph};
use sarp_wire::{GraphDelta, GraphSnapshot, LocalSceneGraph};

/// Why the fusion service stopped.
#[derive(Debug, thiserror::Error)]
pub enum FusionServiceError {
    /// The settings do not make a fusion configuration.
    #[error("fusion settings")]
    Settings(#[source] FusionError),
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
}

impl Default for FusionSettings {
    fn default() -> Self {
        let c = FusionConfig::default();
        Self {
            cell_size_m: c.cell_size_m,
            match_radius_m: c.match_radius_m,
            min_score: c.min_score,
        }
    }
}

impl FusionSettings {
    pub fn config(&self) -> FusionConfig {
        FusionConfig {
            cell_size_m: self.cell_size_m,
            match_radius_m: self.match_radius_m,
            min_score: self.min_score,
        }
    }
}

/// Runs fusion until the shutdown fires; returns the final graph.
pub async fn run(
    ctx: ServiceContext,
    settings: FusionSettings,
) -> Result<GlobalGraph, FusionServiceError> {
    let bus = ctx.bus.clone();
    let keys = bus.keys().clone();
    let mut graph = GlobalGraph::new(settings.config()).map_err(FusionServiceError::Settings)?;
    let locals = bus
        .subscribe::<LocalSceneGraph>(&keys.local_graph_any())
        .await?;
    let deltas = bus.publisher::<GraphDelta>(&keys.graph_delta()).await?;
    let snapshots = bus
        .queryable::<GraphSnapshot>(&keys.graph_snapshot())
        .await?;
    let presence = ctx.announce().await?;
    tracing::info!("graph fusion up");
    loop {
        tokio::select! {
            msg = locals.recv() => {
                let Ok(msg) = msg else { break };
                let received = match msg {
                    Ok(r) => r,
                    Err(e) => {
                        ctx.counters.received_raw();
                        ctx.counters.rejected();
                        tracing::warn!("rejected local graph: {e}");
                        continue;
                    }
                };
                let env = &received.envelope;
                ctx.counters.received_envelope(&env.sender, &received.key, env.seq);
                match graph.fuse(&env.body) {
                    Ok(delta) => {
                        match deltas.put(delta).await {
                            Ok(_) => ctx.counters.published(),
                            Err(e) => tracing::warn!("cannot publish a delta: {}", ErrorChain(&e)),
                        }
                        ctx.counters.set_extra("graph_version", graph.version() as f64);
                        ctx.counters.set_extra("instances", graph.len() as f64);
                    }
                    Err(e) => {
                        ctx.counters.rejected();
                        tracing::warn!(robot = env.body.robot_id, "local graph not fused: {e}");
                    }
                }
            }
            query = snapshots.recv() => {
                let Ok(query) = query else { break };
                match snapshots.reply(&query, graph.snapshot()).await {
                    Ok(_) => ctx.counters.add_extra("snapshots_served", 1.0),
                    Err(e) => tracing::warn!("cannot reply to a snapshot query: {}", ErrorChain(&e)),
                }
            }
            _ = ctx.shutdown.wait() => break,
        }
    }
    presence.close().await;
    Ok(graph)
}
