//! The 120 iTHOR floor plans as ALFRED recorded them: reachable grid points, receptacles with
//! positions, the set of object types and the room type (`ithor_alfred_layouts.json.gz`).
//!
//! Floor plans are kept in numeric order (FloorPlan1, 2, ..., 430) so that every iteration over
//! them, and everything derived from one (waypoints, the split, the dataset), is deterministic.

use crate::data_dir::open_maybe_gz;
use crate::error::WorldError;
use nalgebra::Point3;
use sarp_wire::perception::LabelSet;
use serde::Deserialize;
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::Path;

/// The four iTHOR room types, in the order of their floor plan numbers (1-30, 201-230, ...).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum RoomType {
    Kitchen,
    LivingRoom,
    Bedroom,
    Bathroom,
}

impl RoomType {
    pub const ALL: [RoomType; 4] = [
        RoomType::Kitchen,
        RoomType::LivingRoom,
        RoomType::Bedroom,
        RoomType::Bathroom,
    ];

    /// The name used in the data file (`living_room`, ...).
    pub fn as_str(self) -> &'static str {
        match self {
            RoomType::Kitchen => "kitchen",
            RoomType::LivingRoom => "living_room",
            RoomType::Bedroom => "bedroom",
            RoomType::Bathroom => "bathroom",
        }
    }

    /// The room type a data file or site names (`kitchen`, `living_room`, ...).
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|r| r.as_str() == s)
    }
}

/// A non-pickupable receptacle of the default scene (counter, cabinet, fridge, bed...).
#[derive(Debug, Clone, PartialEq)]
pub struct Receptacle {
    pub object_id: String,
    pub object_type: String,
    /// World position parsed from the object id (AI2-THOR: y up).
    pub position: Point3<f64>,
}

/// One floor plan.
#[derive(Debug, Clone, PartialEq)]
pub struct FloorPlan {
    pub name: String,
    pub number: u32,
    pub room_type: RoomType,
    pub grid_size_m: f64,
    /// Reachable floor points (x, z), sorted by x then z, without duplicates.
    pub reachable_xz: Vec<[f64; 2]>,
    /// The object types of the default scene (includes static ones that have no position here).
    pub object_types: Vec<String>,
    pub receptacles: Vec<Receptacle>,
}

#[derive(Deserialize)]
struct RawFile {
    grid_size_m: f64,
    scenes: BTreeMap<String, RawScene>,
}

#[derive(Deserialize)]
struct RawScene {
    room_type: String,
    reachable_xz: Vec<[f64; 2]>,
    object_types: Vec<String>,
    receptacles: Vec<RawReceptacle>,
}

#[derive(Deserialize)]
struct RawReceptacle {
    #[serde(rename = "objectId")]
    object_id: String,
    #[serde(rename = "objectType")]
    object_type: String,
    position: Xyz,
}

#[derive(Deserialize, Clone, Copy)]
pub(crate) struct Xyz {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

impl Xyz {
    pub(crate) fn point(self) -> Option<Point3<f64>> {
        [self.x, self.y, self.z]
            .iter()
            .all(|v| v.is_finite())
            .then(|| Point3::new(self.x, self.y, self.z))
    }
}

/// All floor plans of the layouts file.
#[derive(Debug, Clone)]
pub struct Layouts {
    plans: Vec<FloorPlan>,
    by_name: HashMap<String, usize>,
    labels: BTreeSet<String>,
}

fn plan_number(name: &str) -> Option<u32> {
    name.strip_prefix("FloorPlan")?.parse().ok()
}

impl Layouts {
    pub fn load(path: &Path) -> Result<Self, WorldError> {
        Self::from_reader(open_maybe_gz(path)?, &path.display().to_string())
    }

    /// Parses the (already decompressed) JSON; `source_name` only labels errors.
    pub fn from_reader(reader: impl std::io::Read, source_name: &str) -> Result<Self, WorldError> {
        let bad = |message: String| WorldError::BadLayouts {
            source_name: source_name.to_string(),
            message,
        };
        let raw: RawFile = serde_json::from_reader(reader).map_err(|e| bad(e.to_string()))?;
        if !(raw.grid_size_m.is_finite() && raw.grid_size_m > 0.0) {
            return Err(bad(format!(
                "grid_size_m {} is not positive",
                raw.grid_size_m
            )));
        }
        let mut plans = Vec::with_capacity(raw.scenes.len());
        for (name, s) in raw.scenes {
            let number = plan_number(&name)
                .ok_or_else(|| bad(format!("scene name {name:?} is not FloorPlanN")))?;
            let room_type = RoomType::parse(&s.room_type)
                .ok_or_else(|| bad(format!("{name}.room_type: unknown {:?}", s.room_type)))?;
            let mut reachable_xz = s.reachable_xz;
            if let Some(i) = reachable_xz
                .iter()
                .position(|p| !(p[0].is_finite() && p[1].is_finite()))
            {
                return Err(bad(format!("{name}.reachable_xz[{i}] is not finite")));
            }
            if reachable_xz.is_empty() {
                return Err(bad(format!("{name}.reachable_xz is empty")));
            }
            reachable_xz.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
            reachable_xz.dedup();
            let mut receptacles = Vec::with_capacity(s.receptacles.len());
            for (i, r) in s.receptacles.into_iter().enumerate() {
                let position = r.position.point().ok_or_else(|| {
                    bad(format!("{name}.receptacles[{i}].position is not finite"))
                })?;
                receptacles.push(Receptacle {
                    object_id: r.object_id,
                    object_type: r.object_type,
                    position,
                });
            }
            plans.push(FloorPlan {
                name,
                number,
                room_type,
                grid_size_m: raw.grid_size_m,
                reachable_xz,
                object_types: s.object_types,
                receptacles,
            });
        }
        plans.sort_by_key(|p| p.number);
        let by_name = plans
            .iter()
            .enumerate()
            .map(|(i, p)| (p.name.clone(), i))
            .collect();
        let labels = plans
            .iter()
            .flat_map(|p| {
                p.object_types
                    .iter()
                    .cloned()
                    .chain(p.receptacles.iter().map(|r| r.object_type.clone()))
            })
            .collect();
        Ok(Self {
            plans,
            by_name,
            labels,
        })
    }

    /// Floor plans in numeric order.
    pub fn iter(&self) -> impl Iterator<Item = &FloorPlan> {
        self.plans.iter()
    }

    pub fn len(&self) -> usize {
        self.plans.len()
    }

    pub fn is_empty(&self) -> bool {
        self.plans.is_empty()
    }

    /// The floor plan by name; the error lists a few valid names so a typo is easy to fix.
    pub fn get(&self, name: &str) -> Result<&FloorPlan, WorldError> {
        self.by_name
            .get(name)
            .map(|&i| &self.plans[i])
            .ok_or_else(|| WorldError::UnknownFloorPlan {
                name: name.to_string(),
                examples: self.examples(),
            })
    }

    pub(crate) fn index_of(&self, name: &str) -> Option<usize> {
        self.by_name.get(name).copied()
    }

    fn examples(&self) -> Vec<String> {
        // First of each room type: covers the four numbering blocks.
        RoomType::ALL
            .iter()
            .filter_map(|rt| self.plans.iter().find(|p| p.room_type == *rt))
            .map(|p| p.name.clone())
            .collect()
    }

    /// Every object type any floor plan knows (its types and its receptacles' types): the label
    /// vocabulary of perception in these scenes.
    pub fn labels(&self) -> LabelSet {
        LabelSet::new(self.labels.iter().cloned())
    }

    pub(crate) fn knows_type(&self, t: &str) -> bool {
        self.labels.contains(t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TINY: &str = r#"{"source":"t","grid_size_m":0.25,"scenes":{
      "FloorPlan2":{"room_type":"kitchen","reachable_xz":[[0.25,0.0],[0.0,0.0]],"object_types":["Apple"],
        "receptacles":[{"objectId":"CounterTop|+00.50|+00.90|+00.00","objectType":"CounterTop","position":{"x":0.5,"y":0.9,"z":0.0},"interact_pose":{"x":0.0,"z":0.0,"rotation":0,"horizon":30}}]},
      "FloorPlan10":{"room_type":"bathroom","reachable_xz":[[0.0,0.0]],"object_types":[],"receptacles":[]}}}"#;

    #[test]
    fn plans_are_in_numeric_order_and_points_sorted() {
        let l = Layouts::from_reader(TINY.as_bytes(), "tiny").unwrap();
        let names: Vec<_> = l.iter().map(|p| p.name.as_str()).collect();
        assert_eq!(names, ["FloorPlan2", "FloorPlan10"]);
        let p = l.get("FloorPlan2").unwrap();
        assert_eq!(p.reachable_xz, vec![[0.0, 0.0], [0.25, 0.0]]);
        assert_eq!(p.room_type, RoomType::Kitchen);
        assert!(l.labels().contains("CounterTop") && l.labels().contains("Apple"));
    }

    #[test]
    fn unknown_floor_plan_lists_valid_ones() {
        let l = Layouts::from_reader(TINY.as_bytes(), "tiny").unwrap();
        let msg = l.get("FloorPlan999").unwrap_err().to_string();
        assert!(
            msg.contains("FloorPlan999") && msg.contains("FloorPlan2"),
            "{msg}"
        );
    }

    #[test]
    fn a_bad_room_type_is_named() {
        let bad = TINY.replace("\"bathroom\"", "\"garage\"");
        let msg = Layouts::from_reader(bad.as_bytes(), "tiny")
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains("FloorPlan10.room_type") && msg.contains("garage"),
            "{msg}"
        );
    }
}
