//! What the crate's tests build their graphs, datasets and requests from.

use crate::model::Datasets;
use nalgebra::{Isometry3, Point3};
use sarp_context::ContextData;
use sarp_fusion::{FusionConfig, GlobalGraph};
use sarp_wire::{Detection, LikelihoodKind, LikelihoodRequest, LocalSceneGraph};
use std::sync::Arc;

/// A views dataset in which `target` is seen with `with` in every image that has it.
pub fn dataset(target: &str, with: &str, other: &str) -> Arc<ContextData> {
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

/// `robot`'s image `seq`, seeing each `(label, world point)` from a pose at the origin.
pub fn image(robot: &str, seq: u64, seen: &[(&str, Point3<f64>)]) -> LocalSceneGraph {
    let pose = Isometry3::translation(0.0, 1.5, 0.0);
    LocalSceneGraph {
        robot_id: robot.into(),
        seq,
        stamp_ns: 0,
        pose,
        detections: seen
            .iter()
            .map(|(label, p)| Detection {
                label: (*label).into(),
                score: 0.9,
                bbox_xyxy: [0.0; 4],
                centroid_camera: pose.inverse_transform_point(p),
            })
            .collect(),
        relations: vec![],
    }
}

/// A graph holding a Sink at (0, 0, 0) and a Toilet at (10, 0, 0).
pub fn graph() -> GlobalGraph {
    let mut g = GlobalGraph::new(FusionConfig::default()).unwrap();
    g.fuse(&image(
        "r",
        0,
        &[
            ("Sink", Point3::new(0.0, 0.9, 0.0)),
            ("Toilet", Point3::new(10.0, 0.9, 0.0)),
        ],
    ))
    .unwrap();
    g
}

pub fn request(kind: LikelihoodKind) -> LikelihoodRequest {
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
pub fn split_datasets() -> Datasets {
    Datasets {
        bias: dataset("Apple", "Toilet", "Sink"),
        prior: dataset("Apple", "Sink", "Toilet"),
    }
}
