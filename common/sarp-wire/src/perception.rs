//! The foreign perception input: what a scene-graph network (e.g. Neural Motifs in a Python node)
//! publishes on `sarp/<fleet>/robot/<id>/perception/raw`, and its validation.
//!
//! The schema is documented in `schemas/raw-perception.schema.json` and in the README. The
//! simulator publishes the same structure in bincode, so one validation path serves both.
//! Unknown JSON fields are ignored (producers may add their own); every listed field is checked.

use crate::messages::{Detection, LocalSceneGraph, Relation};
use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeSet, HashSet};

/// How far from 1 a quaternion's norm may be before it is rejected rather than renormalised.
/// Single-precision producers round to about 1e-7; 1e-3 catches real mistakes (xyzw vs wxyz
/// swaps usually survive this test, but Euler angles and zeros do not).
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// Most objects (and most relations) one image may hold: fusion's own bound
/// (`sarp_fusion::MAX_DETECTIONS_PER_IMAGE`), refused here already so that the relay does not
/// forward what fusion would refuse.
pub const MAX_OBJECTS_PER_IMAGE: usize = 1024;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RawPose {
    pub position: [f64; 3],
    pub orientation_xyzw: [f64; 4],
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RawObject {
    pub label: String,
    pub score: f64,
    pub bbox_xyxy: [f64; 4],
    pub centroid_camera: [f64; 3],
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RawRelation {
    pub subject: i64,
    pub predicate: String,
    pub object: i64,
    pub score: f64,
}

/// One image's scene graph as a foreign network sends it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RawPerception {
    pub robot_id: String,
    pub seq: u64,
    pub stamp_ns: u64,
    pub pose: RawPose,
    pub objects: Vec<RawObject>,
    pub relations: Vec<RawRelation>,
}

/// The vocabulary of object labels perception may use (AI2-THOR object types). Loaded from the
/// data directory by the services; tests build small ones. Every object of every image is
/// looked up here, so membership is a hash probe (foldhash); iteration is in label order.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LabelSet {
    sorted: BTreeSet<String>,
    index: HashSet<String, foldhash::fast::FixedState>,
}

impl LabelSet {
    pub fn new<I: IntoIterator<Item = S>, S: Into<String>>(labels: I) -> Self {
        let sorted: BTreeSet<String> = labels.into_iter().map(Into::into).collect();
        let index = sorted.iter().cloned().collect();
        Self { sorted, index }
    }
    pub fn contains(&self, label: &str) -> bool {
        self.index.contains(label)
    }
    pub fn len(&self) -> usize {
        self.sorted.len()
    }
    pub fn is_empty(&self) -> bool {
        self.sorted.is_empty()
    }
    pub fn iter(&self) -> impl Iterator<Item = &str> {
        self.sorted.iter().map(String::as_str)
    }
}

/// A rejected perception message: the JSON path of the offending field and what is wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {problem}")]
pub struct PerceptionError {
    /// e.g. `objects[2].score`
    pub field: String,
    pub problem: String,
}

fn bad(field: impl Into<String>, problem: impl Into<String>) -> PerceptionError {
    PerceptionError {
        field: field.into(),
        problem: problem.into(),
    }
}

/// The field's name is made only for an error: validation runs on every image a robot sends
/// (the relay's hot path), and naming each field up front cost more than the checks.
fn finite<const N: usize>(
    field: impl FnOnce() -> String,
    v: &[f64; N],
) -> Result<(), PerceptionError> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(bad(
            format!("{}[{i}]", field()),
            format!("{} is not a finite number", v[i]),
        )),
        None => Ok(()),
    }
}

/// Whether `id` can be one chunk of a key expression (and so a robot or fleet id).
pub fn is_valid_id(id: &str) -> bool {
    !id.is_empty()
        && id.len() <= 64
        && id
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_' || b == b'.')
}

impl RawPerception {
    /// Parses the JSON form; the error names line and column.
    pub fn from_json(bytes: &[u8]) -> Result<Self, PerceptionError> {
        serde_json::from_slice(bytes).map_err(|e| {
            bad(
                format!("line {} column {}", e.line(), e.column()),
                format!("invalid perception JSON: {e}"),
            )
        })
    }

    /// Checks every field and converts to the internal message. The quaternion is renormalised
    /// when within [`QUATERNION_NORM_TOLERANCE`] of unit norm.
    pub fn validate(&self, labels: &LabelSet) -> Result<LocalSceneGraph, PerceptionError> {
        self.clone().into_local(labels)
    }

    /// [`validate`](Self::validate), moving the labels and predicates into the internal message
    /// instead of copying them: the relay's path, one image after another.
    pub fn into_local(self, labels: &LabelSet) -> Result<LocalSceneGraph, PerceptionError> {
        if !is_valid_id(&self.robot_id) {
            return Err(bad(
                "robot_id",
                format!(
                    "{:?} is not a valid id (1-64 of [A-Za-z0-9._-])",
                    self.robot_id
                ),
            ));
        }
        if self.objects.len() > MAX_OBJECTS_PER_IMAGE
            || self.relations.len() > MAX_OBJECTS_PER_IMAGE
        {
            return Err(bad(
                "objects",
                format!(
                    "{} objects and {} relations: more than {MAX_OBJECTS_PER_IMAGE} in one image",
                    self.objects.len(),
                    self.relations.len()
                ),
            ));
        }
        finite(|| "pose.position".into(), &self.pose.position)?;
        finite(
            || "pose.orientation_xyzw".into(),
            &self.pose.orientation_xyzw,
        )?;
        let [qx, qy, qz, qw] = self.pose.orientation_xyzw;
        let q = Quaternion::new(qw, qx, qy, qz);
        let norm = q.norm();
        if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
            return Err(bad(
                "pose.orientation_xyzw",
                format!("quaternion norm is {norm:.6}, not 1 (within {QUATERNION_NORM_TOLERANCE})"),
            ));
        }
        let [px, py, pz] = self.pose.position;
        let pose = Isometry3::from_parts(
            Translation3::new(px, py, pz),
            UnitQuaternion::from_quaternion(q),
        );
        let mut detections = Vec::with_capacity(self.objects.len());
        let n = self.objects.len() as i64;
        for (i, o) in self.objects.into_iter().enumerate() {
            let f = |name: &str| format!("objects[{i}].{name}");
            if !labels.contains(&o.label) {
                return Err(bad(
                    f("label"),
                    format!("unknown object type {:?}", o.label),
                ));
            }
            if !(o.score.is_finite() && (0.0..=1.0).contains(&o.score)) {
                return Err(bad(f("score"), format!("{} is outside [0, 1]", o.score)));
            }
            finite(|| f("bbox_xyxy"), &o.bbox_xyxy)?;
            let [x0, y0, x1, y1] = o.bbox_xyxy;
            if x1 < x0 || y1 < y0 {
                return Err(bad(f("bbox_xyxy"), "max corner is below min corner"));
            }
            finite(|| f("centroid_camera"), &o.centroid_camera)?;
            let [cx, cy, cz] = o.centroid_camera;
            detections.push(Detection {
                label: o.label,
                score: o.score as f32,
                bbox_xyxy: [x0 as f32, y0 as f32, x1 as f32, y1 as f32],
                centroid_camera: Point3::new(cx, cy, cz),
            });
        }
        let mut relations = Vec::with_capacity(self.relations.len());
        for (i, r) in self.relations.into_iter().enumerate() {
            let f = |name: &str| format!("relations[{i}].{name}");
            for (name, idx) in [("subject", r.subject), ("object", r.object)] {
                if !(0..n).contains(&idx) {
                    return Err(bad(
                        f(name),
                        format!("index {idx} out of range (the message has {n} objects)"),
                    ));
                }
            }
            if r.subject == r.object {
                return Err(bad(
                    f("object"),
                    "a relation must link two different objects",
                ));
            }
            if r.predicate.trim().is_empty() {
                return Err(bad(f("predicate"), "empty predicate"));
            }
            if !(r.score.is_finite() && (0.0..=1.0).contains(&r.score)) {
                return Err(bad(f("score"), format!("{} is outside [0, 1]", r.score)));
            }
            relations.push(Relation {
                subject: r.subject as u32,
                predicate: r.predicate,
                object: r.object as u32,
                score: r.score as f32,
            });
        }
        Ok(LocalSceneGraph {
            robot_id: self.robot_id,
            seq: self.seq,
            stamp_ns: self.stamp_ns,
            pose,
            detections,
            relations,
        })
    }

    /// The foreign form of an internal local graph (what the simulator publishes, and how tests
    /// write valid input). `validate(from_local(g)) == g` up to f32 rounding of scores.
    pub fn from_local(g: &LocalSceneGraph) -> Self {
        let t = g.pose.translation.vector;
        let q = g.pose.rotation.quaternion();
        RawPerception {
            robot_id: g.robot_id.clone(),
            seq: g.seq,
            stamp_ns: g.stamp_ns,
            pose: RawPose {
                position: [t.x, t.y, t.z],
                orientation_xyzw: [q.i, q.j, q.k, q.w],
            },
            objects: g
                .detections
                .iter()
                .map(|d| RawObject {
                    label: d.label.clone(),
                    score: d.score as f64,
                    bbox_xyxy: d.bbox_xyxy.map(|v| v as f64),
                    centroid_camera: [
                        d.centroid_camera.x,
                        d.centroid_camera.y,
                        d.centroid_camera.z,
                    ],
                })
                .collect(),
            relations: g
                .relations
                .iter()
                .map(|r| RawRelation {
                    subject: r.subject as i64,
                    predicate: r.predicate.clone(),
                    object: r.object as i64,
                    score: r.score as f64,
                })
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EXAMPLE: &str = r#"{"robot_id":"r1","seq":12,"stamp_ns":1700000000000000000,
     "pose":{"position":[1.0,0.0,2.0],"orientation_xyzw":[0,0,0,1]},
     "objects":[{"label":"Banana","score":0.91,"bbox_xyxy":[10,20,50,60],"centroid_camera":[0.4,0.1,1.2]},
                {"label":"CounterTop","score":0.8,"bbox_xyxy":[0,0,100,60],"centroid_camera":[0.5,0.0,1.3]}],
     "relations":[{"subject":0,"predicate":"on","object":1,"score":0.7}]}"#;

    fn labels() -> LabelSet {
        LabelSet::new(["Banana", "CounterTop"])
    }

    fn check_rejects(edit: impl Fn(&mut serde_json::Value), field: &str) {
        let mut v: serde_json::Value = serde_json::from_str(EXAMPLE).unwrap();
        edit(&mut v);
        let raw = RawPerception::from_json(v.to_string().as_bytes());
        let err = match raw {
            Err(e) => e,
            Ok(raw) => raw.validate(&labels()).unwrap_err(),
        };
        assert!(err.field.starts_with(field), "expected {field}, got {err}");
    }

    #[test]
    fn the_documented_example_is_valid() {
        let raw = RawPerception::from_json(EXAMPLE.as_bytes()).unwrap();
        let g = raw.validate(&labels()).unwrap();
        assert_eq!(g.robot_id, "r1");
        assert_eq!(g.detections.len(), 2);
        assert_eq!(g.relations[0].predicate, "on");
        assert_eq!(g.pose.translation.vector.z, 2.0);
        let back = RawPerception::from_local(&g).validate(&labels()).unwrap();
        assert_eq!(back, g);
        // The relay's by-value path gives the same message.
        assert_eq!(raw.into_local(&labels()).unwrap(), g);
    }

    #[test]
    fn a_label_set_is_a_set_in_label_order() {
        let set = LabelSet::new(["Toaster", "Apple", "Toaster", "Mug"]);
        assert_eq!(set.len(), 3);
        assert_eq!(set.iter().collect::<Vec<_>>(), ["Apple", "Mug", "Toaster"]);
        assert!(set.contains("Mug") && !set.contains("mug") && !set.contains(""));
        assert_eq!(set, LabelSet::new(["Mug", "Toaster", "Apple"]));
        assert!(LabelSet::default().is_empty());
    }

    #[test]
    fn each_kind_of_bad_field_is_named() {
        check_rejects(
            |v| v["objects"][0]["label"] = "Spaceship".into(),
            "objects[0].label",
        );
        check_rejects(
            |v| v["relations"][0]["object"] = 5.into(),
            "relations[0].object",
        );
        check_rejects(
            |v| v["relations"][0]["subject"] = (-1).into(),
            "relations[0].subject",
        );
        check_rejects(
            |v| v["objects"][1]["score"] = 1.5.into(),
            "objects[1].score",
        );
        check_rejects(
            |v| v["relations"][0]["score"] = (-0.1).into(),
            "relations[0].score",
        );
        check_rejects(
            |v| v["pose"]["orientation_xyzw"] = serde_json::json!([0, 0, 0, 2]),
            "pose.orientation_xyzw",
        );
        check_rejects(|v| v["robot_id"] = "r1/../r2".into(), "robot_id");
        check_rejects(
            |v| v["objects"][0]["bbox_xyxy"] = serde_json::json!([50, 20, 10, 60]),
            "objects[0].bbox_xyxy",
        );
        // JSON has no NaN literal: a producer that writes one makes invalid JSON.
        let err = RawPerception::from_json(EXAMPLE.replace("0.91", "NaN").as_bytes()).unwrap_err();
        assert!(err.field.starts_with("line 3"), "{err}");
    }

    #[test]
    fn non_finite_numbers_from_bincode_are_rejected() {
        let mut raw = RawPerception::from_json(EXAMPLE.as_bytes()).unwrap();
        raw.objects[0].centroid_camera[2] = f64::INFINITY;
        let err = raw.validate(&labels()).unwrap_err();
        assert_eq!(err.field, "objects[0].centroid_camera[2]");
        raw.objects[0].centroid_camera[2] = 1.0;
        raw.pose.position[0] = f64::NAN;
        assert_eq!(
            raw.validate(&labels()).unwrap_err().field,
            "pose.position[0]"
        );
    }
}
