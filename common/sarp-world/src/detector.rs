//! Simulated perception (algorithm.md Section 4): a detector model standing in for the scene
//! graph network, producing [`LocalSceneGraph`]s like the real one would.
//!
//! The model, per image taken at a camera pose:
//! * Field of view: like the paper's 360-degree camera, every entity (receptacle or placed
//!   object) within [`DetectorModel::range_m`] (1.5 m) of the camera in the floor plane.
//! * Misses: an entity in view is detected with probability
//!   `base_tpr(class) * (1 - distance_falloff * d / range)`, where the class is its
//!   [`SizeClass`] (furniture 0.95, medium objects 0.85, small objects 0.65; falloff 0.25: an
//!   object at the edge of view is seen 25% less often than one at the robot's feet).
//! * False positives: for every label of the scene's label pool with no entity in view, a
//!   spurious detection with probability `false_positive_rate` (0.02) per image, at a uniform
//!   random point of the view disk and a height in [0, 2] m.
//! * Position error: true centroids are jittered by an isotropic Gaussian of
//!   `centroid_sigma_m` (0.05 m) per axis.
//! * Scores: true detections U(0.5, 1), false ones U(0.3, 0.7). Boxes are zero (no image).
//! * Relations: every ground-truth [`crate::scene::SceneRelation`] whose two entities were both
//!   detected, score 0.9. False positives take part in none.
//!
//! Centroids are in the camera frame: `pose⁻¹ · world point`, so that fusion's `pose · centroid`
//! gets the world point back. The randomness comes only from the caller's RNG, so a seeded
//! ChaCha gives the same images on every machine.

use crate::scene::Scene;
use crate::waypoints::floor_distance;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use sarp_wire::{Detection, LocalSceneGraph, Relation};

/// Camera height above the floor (the robot's mast).
pub const CAMERA_HEIGHT_M: f64 = 1.5;

/// The camera pose of a robot standing at floor point `at` with heading `yaw_rad` about +y.
pub fn camera_pose(at: &Point3<f64>, yaw_rad: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(at.x, CAMERA_HEIGHT_M, at.z),
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), yaw_rad),
    )
}

/// How easy a label is to detect.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SizeClass {
    /// Furniture and appliances: the floor plans' receptacle types and other large objects.
    Furniture,
    Medium,
    /// Hand-sized objects.
    Small,
}

const FURNITURE: &[&str] = &[
    "ArmChair",
    "Bathtub",
    "BathtubBasin",
    "Bed",
    "Cabinet",
    "Cart",
    "Chair",
    "CoffeeMachine",
    "CoffeeTable",
    "CounterTop",
    "Desk",
    "DiningTable",
    "Drawer",
    "Dresser",
    "FloorLamp",
    "Fridge",
    "GarbageCan",
    "HandTowelHolder",
    "LaundryHamper",
    "Microwave",
    "Ottoman",
    "Safe",
    "Shelf",
    "ShelvingUnit",
    "SideTable",
    "Sink",
    "SinkBasin",
    "Sofa",
    "StoveBurner",
    "TVStand",
    "Television",
    "Toilet",
    "ToiletPaperHanger",
    "TowelHolder",
    "Toaster",
    "DogBed",
];

const SMALL: &[&str] = &[
    "ButterKnife",
    "CD",
    "CellPhone",
    "CreditCard",
    "DishSponge",
    "Egg",
    "Fork",
    "KeyChain",
    "Knife",
    "Pen",
    "Pencil",
    "PepperShaker",
    "RemoteControl",
    "SaltShaker",
    "SoapBar",
    "Spoon",
    "Watch",
    "Ladle",
    "Spatula",
    "ToiletPaper",
];

pub fn size_class(label: &str) -> SizeClass {
    if FURNITURE.contains(&label) {
        SizeClass::Furniture
    } else if SMALL.contains(&label) {
        SizeClass::Small
    } else {
        SizeClass::Medium
    }
}

/// The detector's parameters; see the module doc for the model.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectorModel {
    pub range_m: f64,
    pub tpr_furniture: f64,
    pub tpr_medium: f64,
    pub tpr_small: f64,
    pub distance_falloff: f64,
    pub false_positive_rate: f64,
    pub centroid_sigma_m: f64,
}

impl Default for DetectorModel {
    fn default() -> Self {
        Self {
            range_m: crate::waypoints::VISIBILITY_M,
            tpr_furniture: 0.95,
            tpr_medium: 0.85,
            tpr_small: 0.65,
            distance_falloff: 0.25,
            false_positive_rate: 0.02,
            centroid_sigma_m: 0.05,
        }
    }
}

impl DetectorModel {
    pub fn base_tpr(&self, label: &str) -> f64 {
        match size_class(label) {
            SizeClass::Furniture => self.tpr_furniture,
            SizeClass::Medium => self.tpr_medium,
            SizeClass::Small => self.tpr_small,
        }
    }

    /// Probability of detecting an entity of `label` at floor distance `d` (0 outside range).
    pub fn detection_probability(&self, label: &str, d: f64) -> f64 {
        if d > self.range_m {
            return 0.0;
        }
        let f = 1.0 - self.distance_falloff * d / self.range_m;
        (self.base_tpr(label) * f).clamp(0.0, 1.0)
    }

    /// One image of `scene` from the camera at `pose`. Its time stamp is `seq` (simulated time;
    /// a live simulator overwrites it).
    pub fn observe<R: Rng>(
        &self,
        scene: &Scene,
        pose: &Isometry3<f64>,
        robot_id: &str,
        seq: u64,
        rng: &mut R,
    ) -> LocalSceneGraph {
        let eye = Point3::from(pose.translation.vector);
        let mut detections = Vec::new();
        let mut entity_det = vec![None; scene.entities.len()];
        let mut in_view = std::collections::BTreeSet::new();
        for (i, e) in scene.entities.iter().enumerate() {
            let d = floor_distance(&eye, &e.position);
            if d > self.range_m {
                continue;
            }
            in_view.insert(e.label.as_str());
            if rng.gen::<f64>() >= self.detection_probability(&e.label, d) {
                continue;
            }
            let noise = Vector3::new(
                gaussian(rng) * self.centroid_sigma_m,
                gaussian(rng) * self.centroid_sigma_m,
                gaussian(rng) * self.centroid_sigma_m,
            );
            entity_det[i] = Some(detections.len() as u32);
            detections.push(Detection {
                label: e.label.clone(),
                score: rng.gen_range(0.5f32..1.0),
                bbox_xyxy: [0.0; 4],
                centroid_camera: pose.inverse_transform_point(&(e.position + noise)),
            });
        }
        for label in &scene.labels {
            if in_view.contains(label.as_str()) || rng.gen::<f64>() >= self.false_positive_rate {
                continue;
            }
            let r = self.range_m * rng.gen::<f64>().sqrt();
            let a = rng.gen_range(0.0..std::f64::consts::TAU);
            let p = Point3::new(
                eye.x + r * a.cos(),
                rng.gen_range(0.0..2.0),
                eye.z + r * a.sin(),
            );
            detections.push(Detection {
                label: label.clone(),
                score: rng.gen_range(0.3f32..0.7),
                bbox_xyxy: [0.0; 4],
                centroid_camera: pose.inverse_transform_point(&p),
            });
        }
        let relations = scene
            .relations
            .iter()
            .filter_map(|r| {
                Some(Relation {
                    subject: entity_det[r.subject]?,
                    predicate: r.predicate.as_str().to_string(),
                    object: entity_det[r.object]?,
                    score: 0.9,
                })
            })
            .collect();
        LocalSceneGraph {
            robot_id: robot_id.to_string(),
            seq,
            stamp_ns: seq,
            pose: *pose,
            detections,
            relations,
        }
    }
}

/// A standard normal sample (Box-Muller; rand_distr is not a dependency).
fn gaussian<R: Rng>(rng: &mut R) -> f64 {
    let u1: f64 = 1.0 - rng.gen::<f64>(); // (0, 1]
    let u2: f64 = rng.gen();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A seed for one image, mixed from a base seed and the image's coordinates (splitmix64), so
/// that images are independent of the order they are generated in.
pub fn image_seed(base: u64, parts: &[u64]) -> u64 {
    let mut s = base ^ 0x9E37_79B9_7F4A_7C15;
    for &p in parts {
        s = splitmix(s ^ p);
    }
    s
}

fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::layout::RoomType;
    use crate::scene::{Entity, EntityKind, SceneRelation};
    use crate::support::Predicate;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn scene() -> Scene {
        let e = |label: &str, x: f64, kind| Entity {
            key: label.into(),
            label: label.into(),
            position: Point3::new(x, 0.9, 0.0),
            kind,
            waypoint: Some(0),
        };
        Scene {
            floor_plan: "FloorPlan1".into(),
            room_type: RoomType::Kitchen,
            trial_id: None,
            entities: vec![
                e("CounterTop", 0.5, EntityKind::Receptacle),
                e("Apple", 0.6, EntityKind::Object),
                e("Mug", 5.0, EntityKind::Object),
            ],
            relations: vec![SceneRelation {
                subject: 1,
                predicate: Predicate::On,
                object: 0,
            }],
            labels: vec![
                "Apple".into(),
                "CounterTop".into(),
                "Mug".into(),
                "Bowl".into(),
            ],
        }
    }

    #[test]
    fn a_perfect_detector_sees_what_is_in_range_in_the_camera_frame() {
        let m = DetectorModel {
            tpr_furniture: 1.0,
            tpr_medium: 1.0,
            distance_falloff: 0.0,
            false_positive_rate: 0.0,
            centroid_sigma_m: 0.0,
            ..DetectorModel::default()
        };
        let pose = camera_pose(&Point3::new(0.0, 0.0, 0.0), std::f64::consts::FRAC_PI_2);
        let g = m.observe(&scene(), &pose, "r1", 3, &mut ChaCha8Rng::seed_from_u64(1));
        let labels: Vec<_> = g.detections.iter().map(|d| d.label.as_str()).collect();
        assert_eq!(labels, ["CounterTop", "Apple"]);
        let world = g.pose * g.detections[1].centroid_camera;
        assert!((world - Point3::new(0.6, 0.9, 0.0)).norm() < 1e-12);
        // Yawed camera: the camera-frame centroid is not the world offset.
        assert!((g.detections[1].centroid_camera - Point3::new(0.6, -0.6, 0.0)).norm() > 0.1);
        assert_eq!(g.relations.len(), 1);
        assert_eq!((g.relations[0].subject, g.relations[0].object), (1, 0));
        assert_eq!(g.relations[0].predicate, "on");
    }

    #[test]
    fn observing_is_deterministic_given_a_seed() {
        let m = DetectorModel {
            false_positive_rate: 0.5,
            ..DetectorModel::default()
        };
        let pose = camera_pose(&Point3::origin(), 0.0);
        let a = m.observe(&scene(), &pose, "r", 0, &mut ChaCha8Rng::seed_from_u64(7));
        let b = m.observe(&scene(), &pose, "r", 0, &mut ChaCha8Rng::seed_from_u64(7));
        assert_eq!(a, b);
    }

    #[test]
    fn the_empirical_detection_rate_follows_the_model() {
        let m = DetectorModel::default();
        let pose = camera_pose(&Point3::origin(), 0.0);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let n = 4000;
        let hits = (0..n)
            .filter(|&i| {
                m.observe(&scene(), &pose, "r", i, &mut rng)
                    .detections
                    .iter()
                    .any(|d| d.label == "Apple")
            })
            .count();
        let expected = m.detection_probability("Apple", 0.6);
        let got = hits as f64 / n as f64;
        assert!((got - expected).abs() < 0.03, "{got} vs {expected}");
    }

    #[test]
    fn image_seeds_differ_by_part() {
        assert_ne!(image_seed(1, &[1, 2]), image_seed(1, &[2, 1]));
        assert_eq!(image_seed(1, &[1, 2]), image_seed(1, &[1, 2]));
    }
}
