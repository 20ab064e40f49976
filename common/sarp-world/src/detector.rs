//! Simulated perception (`docs/design.md` §4): a detector model standing in for the scene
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
//! The above is [`DetectorRegime::Ideal`], the default and today's model. [`DetectorRegime::Yolo`]
//! replaces the rates (`docs/design.md` §4): each class's true-positive rate is the one
//! COS-POMDP measured for YOLOv5 in AI2-THOR ([`YOLO_RATES`]), with no distance falloff (the
//! measured rate is per image with the object in view, whatever its distance), and its
//! false-positive rate per image is the measured one: for every label of the scene's pool with
//! no entity in view, one spurious detection with that probability per image, exactly the
//! Ideal generator with a per-class probability. A class COS-POMDP did not measure takes the
//! mean of its group's measured classes ([`yolo_rates`]).
//!
//! [`DetectorModel::fp_relations`] (off by default): a scene-graph network relates every box it
//! outputs, so each false positive is related (`near`, score 0.9) to the true detection whose
//! (jittered) centroid is nearest to it, when the image has one. The relation uses no
//! randomness, so the detections are the same with the option on or off.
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

pub(crate) const FURNITURE: &[&str] = &[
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

pub(crate) const SMALL: &[&str] = &[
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

/// Which detection rates the simulated perception has (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum DetectorRegime {
    /// Today's model (the default): size-class TPRs 0.95/0.85/0.65 with distance falloff, 2%
    /// false positives per label and image.
    #[default]
    Ideal,
    /// COS-POMDP's per-class YOLOv5 rates in AI2-THOR ([`YOLO_RATES`]).
    Yolo,
}

impl DetectorRegime {
    pub const ALL: [DetectorRegime; 2] = [DetectorRegime::Ideal, DetectorRegime::Yolo];

    /// The CLI spelling (`--detector ideal|yolo`).
    pub fn as_str(self) -> &'static str {
        match self {
            DetectorRegime::Ideal => "ideal",
            DetectorRegime::Yolo => "yolo",
        }
    }
}

impl std::fmt::Display for DetectorRegime {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for DetectorRegime {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        DetectorRegime::ALL
            .into_iter()
            .find(|r| r.as_str() == s)
            .ok_or_else(|| format!("unknown detector {s:?}; expected ideal or yolo"))
    }
}

/// The group whose mean a class COS-POMDP did not measure takes in the Yolo regime.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum YoloGroup {
    /// Furniture and appliances: Television and Faucet (`docs/design.md` §4; Faucet is
    /// [`SizeClass::Medium`] in the Ideal model's lists but is a fixture).
    Furniture,
    /// Hand-sized objects: the measured classes of [`SizeClass::Small`] (Knife, PepperShaker,
    /// CreditCard, RemoteControl, CellPhone).
    Small,
    /// Everything else: the remaining measured classes, all hand-held but larger than a hand
    /// (Bowl, AlarmClock, Book, Candle, ScrubBrush). Our choice (`docs/design.md` §4); these
    /// are the measured classes [`size_class`] calls medium.
    Medium,
}

/// COS-POMDP's YOLOv5 rates in AI2-THOR (`experiments/thor/detector_params.csv`, as listed in
/// `docs/design.md` §4): class, true-positive rate, false-positive rate per image, group.
pub const YOLO_RATES: &[(&str, f64, f64, YoloGroup)] = &[
    ("Bowl", 0.606, 0.115, YoloGroup::Medium),
    ("Knife", 0.381, 0.094, YoloGroup::Small),
    ("PepperShaker", 0.377, 0.087, YoloGroup::Small),
    ("CreditCard", 0.429, 0.043, YoloGroup::Small),
    ("RemoteControl", 0.696, 0.045, YoloGroup::Small),
    ("Television", 0.853, 0.052, YoloGroup::Furniture),
    ("AlarmClock", 0.796, 0.074, YoloGroup::Medium),
    ("Book", 0.626, 0.049, YoloGroup::Medium),
    ("CellPhone", 0.500, 0.039, YoloGroup::Small),
    ("Candle", 0.643, 0.099, YoloGroup::Medium),
    ("Faucet", 0.904, 0.137, YoloGroup::Furniture),
    ("ScrubBrush", 0.294, 0.024, YoloGroup::Medium),
];

/// The mean (TPR, FPR) of a group's measured classes.
pub fn yolo_group_rates(group: YoloGroup) -> (f64, f64) {
    let (mut t, mut f, mut n) = (0.0, 0.0, 0.0);
    for &(_, tpr, fpr, g) in YOLO_RATES {
        if g == group {
            t += tpr;
            f += fpr;
            n += 1.0;
        }
    }
    (t / n, f / n)
}

/// The Yolo regime's (TPR, FPR per image) of a label: its measured rates, else its group's
/// mean (furniture for [`SizeClass::Furniture`], small for [`SizeClass::Small`], else medium).
pub fn yolo_rates(label: &str) -> (f64, f64) {
    if let Some(&(_, t, f, _)) = YOLO_RATES.iter().find(|r| r.0 == label) {
        return (t, f);
    }
    yolo_group_rates(match size_class(label) {
        SizeClass::Furniture => YoloGroup::Furniture,
        SizeClass::Small => YoloGroup::Small,
        SizeClass::Medium => YoloGroup::Medium,
    })
}

/// The detector's parameters; see the module doc for the model. The size-class TPRs, the
/// falloff and `false_positive_rate` are the Ideal regime's; the Yolo regime ignores them.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectorModel {
    /// Which rates (default: [`DetectorRegime::Ideal`], today's).
    pub regime: DetectorRegime,
    /// Relate each false positive to the nearest true detection (default off).
    pub fp_relations: bool,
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
            regime: DetectorRegime::Ideal,
            fp_relations: false,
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
    /// The default model in the given regime.
    pub fn with_regime(regime: DetectorRegime) -> Self {
        Self {
            regime,
            ..Self::default()
        }
    }

    /// The true-positive rate of `label` at the robot's feet.
    pub fn base_tpr(&self, label: &str) -> f64 {
        match self.regime {
            DetectorRegime::Ideal => match size_class(label) {
                SizeClass::Furniture => self.tpr_furniture,
                SizeClass::Medium => self.tpr_medium,
                SizeClass::Small => self.tpr_small,
            },
            DetectorRegime::Yolo => yolo_rates(label).0,
        }
    }

    /// Probability of detecting an entity of `label` at floor distance `d` (0 outside range).
    pub fn detection_probability(&self, label: &str, d: f64) -> f64 {
        if d > self.range_m {
            return 0.0;
        }
        match self.regime {
            DetectorRegime::Ideal => {
                let f = 1.0 - self.distance_falloff * d / self.range_m;
                (self.base_tpr(label) * f).clamp(0.0, 1.0)
            }
            DetectorRegime::Yolo => self.base_tpr(label).clamp(0.0, 1.0),
        }
    }

    /// Probability per image of a spurious detection of `label` when no entity of it is in
    /// view.
    pub fn false_positive_probability(&self, label: &str) -> f64 {
        match self.regime {
            DetectorRegime::Ideal => self.false_positive_rate,
            DetectorRegime::Yolo => yolo_rates(label).1,
        }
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
        let true_detections = detections.len();
        for label in &scene.labels {
            if in_view.contains(label.as_str())
                || rng.gen::<f64>() >= self.false_positive_probability(label)
            {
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
        let mut relations: Vec<Relation> = scene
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
        if self.fp_relations && true_detections > 0 {
            for f in true_detections..detections.len() {
                let p = detections[f].centroid_camera;
                let nearest = (0..true_detections)
                    .min_by(|&a, &b| {
                        let da = (detections[a].centroid_camera - p).norm();
                        let db = (detections[b].centroid_camera - p).norm();
                        da.total_cmp(&db)
                    })
                    .unwrap_or(0);
                relations.push(Relation {
                    subject: f as u32,
                    predicate: crate::support::Predicate::Near.as_str().to_string(),
                    object: nearest as u32,
                    score: 0.9,
                });
            }
        }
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
    fn the_default_is_todays_ideal_model() {
        let m = DetectorModel::default();
        assert_eq!(m.regime, DetectorRegime::Ideal);
        assert!(!m.fp_relations);
        assert_eq!(
            (
                m.tpr_furniture,
                m.tpr_medium,
                m.tpr_small,
                m.false_positive_rate
            ),
            (0.95, 0.85, 0.65, 0.02)
        );
        assert_eq!(m.base_tpr("CounterTop"), 0.95);
        assert_eq!(m.false_positive_probability("Bowl"), 0.02);
        let f = 1.0 - 0.25 * 0.6 / m.range_m;
        assert_eq!(
            m.detection_probability("Apple", 0.6),
            (0.85 * f).clamp(0.0, 1.0)
        );
        for r in DetectorRegime::ALL {
            assert_eq!(r.as_str().parse::<DetectorRegime>().unwrap(), r);
        }
        assert!("perfect".parse::<DetectorRegime>().is_err());
    }

    #[test]
    fn yolo_rates_are_the_measured_ones_or_their_groups_mean() {
        assert_eq!(yolo_rates("Bowl"), (0.606, 0.115));
        assert_eq!(yolo_rates("ScrubBrush"), (0.294, 0.024));
        let close = |a: (f64, f64), b: (f64, f64)| {
            assert!(
                (a.0 - b.0).abs() < 1e-12 && (a.1 - b.1).abs() < 1e-12,
                "{a:?} {b:?}"
            )
        };
        close(
            yolo_rates("Fridge"),
            ((0.853 + 0.904) / 2.0, (0.052 + 0.137) / 2.0),
        );
        close(
            yolo_rates("Fork"),
            (
                (0.381 + 0.377 + 0.429 + 0.696 + 0.500) / 5.0,
                (0.094 + 0.087 + 0.043 + 0.045 + 0.039) / 5.0,
            ),
        );
        close(
            yolo_rates("Apple"),
            (
                (0.606 + 0.796 + 0.626 + 0.643 + 0.294) / 5.0,
                (0.115 + 0.074 + 0.049 + 0.099 + 0.024) / 5.0,
            ),
        );
        let m = DetectorModel::with_regime(DetectorRegime::Yolo);
        assert_eq!(m.detection_probability("Bowl", 1.4), 0.606);
        assert_eq!(m.detection_probability("Bowl", 1.6), 0.0);
        assert_eq!(m.false_positive_probability("Bowl"), 0.115);
    }

    #[test]
    fn yolo_images_follow_the_measured_rates() {
        let m = DetectorModel::with_regime(DetectorRegime::Yolo);
        let pose = camera_pose(&Point3::origin(), 0.0);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let n = 6000;
        let (mut apple, mut bowl) = (0, 0);
        for i in 0..n {
            let g = m.observe(&scene(), &pose, "r", i, &mut rng);
            apple += usize::from(g.detections.iter().any(|d| d.label == "Apple"));
            // No bowl in the scene: every bowl is a false positive.
            bowl += usize::from(g.detections.iter().any(|d| d.label == "Bowl"));
        }
        let (tpr, _) = yolo_rates("Apple");
        let got = apple as f64 / n as f64;
        assert!((got - tpr).abs() < 0.02, "apple {got} vs {tpr}");
        let got = bowl as f64 / n as f64;
        assert!((got - 0.115).abs() < 0.015, "bowl fp {got}");
    }

    #[test]
    fn fp_relations_tie_each_false_positive_to_the_nearest_true_detection() {
        let base = DetectorModel {
            tpr_furniture: 1.0,
            tpr_medium: 1.0,
            distance_falloff: 0.0,
            false_positive_rate: 1.0,
            centroid_sigma_m: 0.0,
            ..DetectorModel::default()
        };
        let on = DetectorModel {
            fp_relations: true,
            ..base.clone()
        };
        let pose = camera_pose(&Point3::origin(), 0.0);
        let a = base.observe(&scene(), &pose, "r", 0, &mut ChaCha8Rng::seed_from_u64(2));
        let b = on.observe(&scene(), &pose, "r", 0, &mut ChaCha8Rng::seed_from_u64(2));
        assert_eq!(a.detections, b.detections, "the option draws no randomness");
        assert_eq!(&b.relations[..a.relations.len()], &a.relations[..]);
        // CounterTop and Apple are true; Mug (out of view) and Bowl are false positives.
        let fps: Vec<_> = b.relations[a.relations.len()..].to_vec();
        assert_eq!(fps.len(), 2);
        for r in &fps {
            assert!(r.subject >= 2 && r.object < 2 && r.predicate == "near");
            let p = b.detections[r.subject as usize].centroid_camera;
            let d = |i: usize| (b.detections[i].centroid_camera - p).norm();
            assert!(d(r.object as usize) <= d(1 - r.object as usize));
        }
    }

    #[test]
    fn image_seeds_differ_by_part() {
        assert_ne!(image_seed(1, &[1, 2]), image_seed(1, &[2, 1]));
        assert_eq!(image_seed(1, &[1, 2]), image_seed(1, &[1, 2]));
    }
}
