//! Graph fusion: every robot's local scene graphs fused into one global scene graph
//! (`sarp_fusion::GlobalGraph`, instance hashing), its versioned deltas published on
//! `sarp/<fleet>/graph/delta`, and the whole graph served as a snapshot by a queryable on
//! `sarp/<fleet>/graph/snapshot` for late joiners and restarted services.
//!
//! Every fused local graph gives one delta, also when nothing changed (`version ==
//! base_version`): followers ignore it, but it tells the policy that the robot's image has been
//! fused, so it can ask inference about a graph that contains it.

use sarp_bus::bus::bincode_encoding;
use sarp_bus::service::ServiceContext;
use sarp_bus::{now_ns, BusError};
use sarp_fusion::{FusionConfig, GlobalGraph};
use sarp_wire::codec::encode;
use sarp_wire::{Envelope, GraphDelta, GraphSnapshot, LocalSceneGraph, WireType};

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

fn zerr(context: &str) -> impl FnOnce(zenoh::Error) -> BusError + '_ {
    move |e| BusError::Zenoh {
        context: context.to_owned(),
        message: e.to_string(),
    }
}

/// Runs fusion until the shutdown fires; returns the final graph.
pub async fn run(ctx: ServiceContext, settings: FusionSettings) -> Result<GlobalGraph, BusError> {
    let bus = ctx.bus.clone();
    let keys = bus.keys().clone();
    let mut graph = GlobalGraph::new(settings.config()).map_err(|e| BusError::Zenoh {
        context: "fusion settings".into(),
        message: e.to_string(),
    })?;
    let locals = bus
        .subscribe::<LocalSceneGraph>(&keys.local_graph_any())
        .await?;
    let deltas = bus.publisher::<GraphDelta>(&keys.graph_delta()).await?;
    let snapshot_key = keys.graph_snapshot();
    let queryable = bus
        .session()
        .declare_queryable(snapshot_key.clone())
        .await
        .map_err(zerr("declaring the snapshot queryable"))?;
    let _presence = ctx.announce().await?;
    let mut snapshot_seq = 0u64;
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
                            Err(e) => tracing::warn!("cannot publish a delta: {e}"),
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
            query = queryable.recv_async() => {
                let Ok(query) = query else { break };
                let envelope = Envelope::new(bus.sender(), snapshot_seq, now_ns(), graph.snapshot());
                snapshot_seq += 1;
                let reply = query
                    .reply(snapshot_key.clone(), encode(&envelope))
                    .encoding(bincode_encoding(<Envelope<GraphSnapshot>>::TYPE_NAME))
                    .await;
                match reply {
                    Ok(()) => ctx.counters.add_extra("snapshots_served", 1.0),
                    Err(e) => tracing::warn!("cannot reply to a snapshot query: {e}"),
                }
            }
            _ = ctx.shutdown.wait() => break,
        }
    }
    Ok(graph)
}

/// Asks the fusion service for the global graph (what late joiners do). `None` when no
/// fusion service answered within `timeout`.
pub async fn query_snapshot(
    bus: &sarp_bus::Bus,
    timeout: std::time::Duration,
) -> Result<Option<Envelope<GraphSnapshot>>, BusError> {
    let key = bus.keys().graph_snapshot();
    let replies = bus
        .session()
        .get(key.clone())
        .timeout(timeout)
        .await
        .map_err(zerr("querying the graph snapshot"))?;
    let mut best: Option<Envelope<GraphSnapshot>> = None;
    while let Ok(reply) = replies.recv_async().await {
        let Ok(sample) = reply.result() else { continue };
        let bytes = sample.payload().to_bytes();
        match sarp_wire::codec::decode::<Envelope<GraphSnapshot>>(&key, &bytes) {
            Ok(env) => {
                if best
                    .as_ref()
                    .is_none_or(|b| b.body.version < env.body.version)
                {
                    best = Some(env);
                }
            }
            Err(e) => tracing::warn!("bad snapshot reply: {e}"),
        }
    }
    Ok(best)
}
