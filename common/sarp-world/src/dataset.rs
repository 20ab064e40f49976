//! The scene-graph dataset `D` from local views of the training floor plans (`docs/design.md`
//! §5, source (a)): one image per (floor plan, trial, waypoint), the detector's local graph
//! reduced to its label set and its (label, predicate, label) triplets.
//!
//! Only [`Split::Train`](crate::split::Split) floor plans are used, so evaluation floor plans
//! never inform the context model. The JSON-lines format, one image per line, is the one
//! `sarp-context` reads: `{"labels":[...],"triplets":[["Apple","on","CounterTop"],...],
//! "scene":"FloorPlan7"}` (labels and triplets sorted and distinct). Images with no detection
//! are left out: they carry no co-occurrence.

use crate::detector::{camera_pose, image_seed, DetectorModel};
use crate::error::WorldError;
use crate::split::{floor_plans_of, Split};
use crate::world::World;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sarp_wire::LocalSceneGraph;
use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;
use std::io::Write;

/// One image of `D`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Image {
    pub labels: Vec<String>,
    pub triplets: Vec<(String, String, String)>,
    pub scene: String,
}

impl Image {
    /// Reduces a local scene graph to labels and label triplets.
    pub fn from_local(g: &LocalSceneGraph, scene: &str) -> Self {
        let labels: BTreeSet<String> = g.detections.iter().map(|d| d.label.clone()).collect();
        let triplets: BTreeSet<(String, String, String)> = g
            .relations
            .iter()
            .filter_map(|r| {
                let s = g.detections.get(r.subject as usize)?;
                let o = g.detections.get(r.object as usize)?;
                Some((s.label.clone(), r.predicate.clone(), o.label.clone()))
            })
            .collect();
        Self {
            labels: labels.into_iter().collect(),
            triplets: triplets.into_iter().collect(),
            scene: scene.to_string(),
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct DatasetConfig {
    /// Trials per training floor plan, first in file order (`None`: all).
    pub trials_per_scene: Option<usize>,
    pub seed: u64,
    pub model: DetectorModel,
}

impl Default for DatasetConfig {
    fn default() -> Self {
        Self {
            trials_per_scene: None,
            seed: 1,
            model: DetectorModel::default(),
        }
    }
}

/// Builds `D` from the training floor plans, in floor plan / trial / waypoint order.
pub fn build_dataset(world: &World, config: &DatasetConfig) -> Result<Vec<Image>, WorldError> {
    let mut images = Vec::new();
    for plan in floor_plans_of(world.layouts(), Split::Train) {
        let wps = world.waypoints(&plan.name)?;
        for (t, trial) in world
            .trials(&plan.name)
            .take(config.trials_per_scene.unwrap_or(usize::MAX))
            .enumerate()
        {
            let scene = world.scene_of(trial)?;
            for (w, pos) in wps.positions.iter().enumerate() {
                let seed = image_seed(config.seed, &[u64::from(plan.number), t as u64, w as u64]);
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                let g =
                    config
                        .model
                        .observe(&scene, &camera_pose(pos, 0.0), "sim", w as u64, &mut rng);
                if !g.detections.is_empty() {
                    images.push(Image::from_local(&g, &plan.name));
                }
            }
        }
    }
    Ok(images)
}

/// Writes images as JSON lines.
pub fn write_dataset(images: &[Image], mut w: impl Write) -> Result<(), WorldError> {
    for img in images {
        serde_json::to_writer(&mut w, img).map_err(|e| WorldError::Write(e.into()))?;
        w.write_all(b"\n").map_err(WorldError::Write)?;
    }
    w.flush().map_err(WorldError::Write)
}
