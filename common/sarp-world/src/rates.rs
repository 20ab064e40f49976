//! Measured per-class detection rates, in the sense the POMDP's observation model uses them
//! (paper Sec. IV, "POMDP model"; `docs/design.md` §2): after arriving at waypoint r,
//! `P(Detected | target at r) = TPR` and `P(Detected | target elsewhere) = FPR`.
//!
//! "Detected at r" is [`target_detected_at`]: the image taken at r has a detection of the label
//! whose world position (pose times centroid) belongs to r ([`WaypointMap::assign`]). Views of
//! neighbouring waypoints overlap (1.5 m visibility, waypoints a few metres apart), and counting
//! any detection would make the robot "detect" at r a target that is at its neighbour (FPR of
//! 0.1-0.3 for common classes); the region rule keeps the observation about r. The simulated
//! agents must produce their `Detected`/`NotDetected` with the same function.
//!
//! The unit of counting is (trial, waypoint, label): the label is *present* at r when an entity
//! of it is assigned to r. Labels are those of each scene's label pool. Rates carry a +1/+2
//! (Laplace) correction so that no probability is exactly 0 or 1, which a Bayes update could
//! never recover from.

use crate::detector::{camera_pose, image_seed, DetectorModel};
use crate::error::WorldError;
use crate::layout::FloorPlan;
use crate::waypoints::WaypointMap;
use crate::world::World;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sarp_wire::LocalSceneGraph;
use std::collections::{BTreeMap, BTreeSet};

/// Counts and rates of one label.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ClassRates {
    pub present: u64,
    pub detected_present: u64,
    pub absent: u64,
    pub detected_absent: u64,
}

impl ClassRates {
    pub fn tpr(&self) -> f64 {
        (self.detected_present as f64 + 1.0) / (self.present as f64 + 2.0)
    }
    pub fn fpr(&self) -> f64 {
        (self.detected_absent as f64 + 1.0) / (self.absent as f64 + 2.0)
    }
}

/// Runs the detector at every waypoint of the first `trials_per_scene` trials of each given
/// floor plan (all trials for `None`) and counts, per label. Image seeds are derived from `seed`
/// and the (floor plan, trial, waypoint), as in the dataset.
pub fn measure_rates(
    world: &World,
    plans: &[&FloorPlan],
    model: &DetectorModel,
    trials_per_scene: Option<usize>,
    seed: u64,
) -> Result<BTreeMap<String, ClassRates>, WorldError> {
    let mut out: BTreeMap<String, ClassRates> = BTreeMap::new();
    for plan in plans {
        let wps = world.waypoints(&plan.name)?;
        for (t, trial) in world
            .trials(&plan.name)
            .take(trials_per_scene.unwrap_or(usize::MAX))
            .enumerate()
        {
            let scene = world.scene_of(trial)?;
            for (w, pos) in wps.positions.iter().enumerate() {
                let mut rng = ChaCha8Rng::seed_from_u64(image_seed(
                    seed,
                    &[u64::from(plan.number), t as u64, w as u64],
                ));
                let g = model.observe(&scene, &camera_pose(pos, 0.0), "sim", 0, &mut rng);
                let seen: BTreeSet<&str> = g
                    .detections
                    .iter()
                    .filter(|d| wps.assign(&(g.pose * d.centroid_camera)) == Some(w))
                    .map(|d| d.label.as_str())
                    .collect();
                let present: BTreeSet<&str> = scene
                    .entities
                    .iter()
                    .filter(|e| e.waypoint == Some(w))
                    .map(|e| e.label.as_str())
                    .collect();
                for label in &scene.labels {
                    let c = out.entry(label.clone()).or_default();
                    let det = seen.contains(label.as_str());
                    if present.contains(label.as_str()) {
                        c.present += 1;
                        c.detected_present += u64::from(det);
                    } else {
                        c.absent += 1;
                        c.detected_absent += u64::from(det);
                    }
                }
            }
        }
    }
    Ok(out)
}

/// The POMDP observation of `label` at waypoint `waypoint` from one image: whether some
/// detection of it lies, in the world, in that waypoint's region.
pub fn target_detected_at(
    g: &LocalSceneGraph,
    label: &str,
    waypoint: usize,
    waypoints: &WaypointMap,
) -> bool {
    g.detections.iter().any(|d| {
        d.label == label && waypoints.assign(&(g.pose * d.centroid_camera)) == Some(waypoint)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::layout::{FloorPlan, Receptacle, RoomType};
    use nalgebra::{Isometry3, Point3};
    use sarp_wire::Detection;

    #[test]
    fn a_target_counts_only_in_its_own_waypoint_region() {
        let pts: Vec<[f64; 2]> = (0..=16).map(|i| [f64::from(i) * 0.25, 0.0]).collect();
        let rec = |x: f64| Receptacle {
            object_id: format!("Shelf|{x}"),
            object_type: "Shelf".into(),
            position: Point3::new(x, 0.5, 0.0),
        };
        let plan = FloorPlan {
            name: "FloorPlan1".into(),
            number: 1,
            room_type: RoomType::Kitchen,
            grid_size_m: 0.25,
            reachable_xz: pts,
            object_types: vec![],
            receptacles: vec![rec(0.0), rec(4.0)],
        };
        let wps = WaypointMap::select(&plan);
        let at = |x: f64| wps.positions.iter().position(|p| p.x == x).unwrap();
        let (w0, w4) = (at(0.0), at(4.0));
        // A camera at x = 1.1 m sees an apple at x = 2.5 m: that is the 4 m waypoint's region
        // (1.5 m from it), not the 0 m waypoint's (2.5 m away).
        let pose = Isometry3::translation(1.1, 1.5, 0.0);
        let g = LocalSceneGraph {
            robot_id: "r".into(),
            seq: 0,
            stamp_ns: 0,
            pose,
            detections: vec![Detection {
                label: "Apple".into(),
                score: 0.9,
                bbox_xyxy: [0.0; 4],
                centroid_camera: Point3::new(1.4, -0.6, 0.0),
            }],
            relations: vec![],
        };
        assert!(target_detected_at(&g, "Apple", w4, &wps));
        assert!(!target_detected_at(&g, "Apple", w0, &wps));
        assert!(!target_detected_at(&g, "Mug", w4, &wps));
    }
}
