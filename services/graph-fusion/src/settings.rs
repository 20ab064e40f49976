//! The fusion service's settings (`--service-config`): the fusion configuration, the state
//! directory and the snapshot query budget.

use sarp_fusion::{FusionConfig, MissForgetting};
use sarp_store::StoreOptions;
use std::path::PathBuf;

/// Snapshot queries answered per second by default (and as a burst): a follower asks once
/// when it starts or misses a delta, `sarp graph show` once; a peer asking in a loop would
/// otherwise keep fusion encoding its whole graph instead of fusing.
pub const DEFAULT_SNAPSHOT_QUERIES_PER_S: f64 = 20.0;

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
