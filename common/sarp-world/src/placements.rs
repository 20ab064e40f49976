//! ALFRED trial placements: each trial is one randomised arrangement of a floor plan's pickupable
//! objects (`alfred_trials_scene_init.jsonl.gz`, or any JSON-lines file with the same fields).
//!
//! Only `trial_id`, `split`, `floor_plan` and `object_poses[].{objectName, objectType, position}`
//! are read; other fields are ignored, so a user's file may carry its own. Every line is checked
//! against the layouts (known floor plan, known object type) at load time, so a bad file fails
//! once, up front, with its line number.
//!
//! By default (today's behaviour) an object type must be one some floor plan lists. Placements
//! from another source may use other AI2-THOR types: with [`PlacementOptions::object_types`]
//! a type the object-types table knows is accepted too (its size class is the table's,
//! [`ObjectTypes::size_class`]), and with [`UnknownTypes::Skip`] (`--skip-unknown-types`) an
//! object of a type no table knows is dropped and counted ([`Placements::skipped`]) instead of
//! failing the load.

use crate::data_dir::open_maybe_gz;
use crate::error::WorldError;
use crate::layout::{Layouts, Xyz};
use crate::object_types::ObjectTypes;
use nalgebra::Point3;
use serde::Deserialize;
use std::collections::HashMap;
use std::io::BufRead;
use std::path::Path;

/// One pickupable/moveable object of a trial.
#[derive(Debug, Clone, PartialEq)]
pub struct PlacedObject {
    /// ALFRED's objectName; not unique (ALFRED spawns duplicates under one name).
    pub name: String,
    pub object_type: String,
    pub position: Point3<f64>,
}

/// One ALFRED trial.
#[derive(Debug, Clone, PartialEq)]
pub struct Trial {
    pub trial_id: String,
    /// ALFRED split (`train`, `valid_seen`, ...); empty when the file has none.
    pub split: String,
    pub floor_plan: String,
    pub objects: Vec<PlacedObject>,
    /// 1-based line in the source file, for messages.
    pub line: usize,
}

#[derive(Deserialize)]
struct RawTrial {
    trial_id: String,
    #[serde(default)]
    split: Option<String>,
    floor_plan: String,
    object_poses: Vec<RawPose>,
}

#[derive(Deserialize)]
struct RawPose {
    #[serde(rename = "objectName")]
    object_name: String,
    #[serde(rename = "objectType")]
    object_type: String,
    position: Xyz,
}

/// What to do with an object whose type neither the floor plans nor the table know.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum UnknownTypes {
    /// Fail the load, naming the line and the type (the default, today's behaviour).
    #[default]
    Error,
    /// Drop the object and count it (`--skip-unknown-types`).
    Skip,
}

/// How placements are checked; `Default` is today's behaviour (floor-plan types only, an
/// unknown type is an error).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PlacementOptions {
    /// Also accept the types of this table (e.g. [`ObjectTypes::load_from_dir`]).
    pub object_types: Option<ObjectTypes>,
    pub unknown_types: UnknownTypes,
}

/// All trials of a placements file, grouped by floor plan (file order within a floor plan).
#[derive(Debug, Clone, Default)]
pub struct Placements {
    trials: Vec<Trial>,
    by_plan: HashMap<String, Vec<usize>>,
    skipped: usize,
    skipped_types: std::collections::BTreeMap<String, usize>,
}

impl Placements {
    pub fn load(path: &Path, layouts: &Layouts) -> Result<Self, WorldError> {
        Self::from_reader(open_maybe_gz(path)?, &path.display().to_string(), layouts)
    }

    /// [`Placements::load`] with options (other object types, skipping unknown ones).
    pub fn load_with(
        path: &Path,
        layouts: &Layouts,
        options: &PlacementOptions,
    ) -> Result<Self, WorldError> {
        Self::from_reader_with(
            open_maybe_gz(path)?,
            &path.display().to_string(),
            layouts,
            options,
        )
    }

    /// Reads JSON lines (blank lines are skipped); `source_name` only labels errors.
    pub fn from_reader(
        reader: impl BufRead,
        source_name: &str,
        layouts: &Layouts,
    ) -> Result<Self, WorldError> {
        Self::from_reader_with(reader, source_name, layouts, &PlacementOptions::default())
    }

    /// [`Placements::from_reader`] with options.
    pub fn from_reader_with(
        reader: impl BufRead,
        source_name: &str,
        layouts: &Layouts,
        options: &PlacementOptions,
    ) -> Result<Self, WorldError> {
        let line_err = |line: usize, message: String| WorldError::BadPlacementLine {
            source_name: source_name.to_string(),
            line,
            message,
        };
        let mut out = Placements::default();
        for (i, text) in reader.lines().enumerate() {
            let line = i + 1;
            let text = text.map_err(|e| line_err(line, format!("read error: {e}")))?;
            if text.trim().is_empty() {
                continue;
            }
            let raw: RawTrial = serde_json::from_str(&text)
                .map_err(|e| line_err(line, format!("column {}: {e}", e.column())))?;
            if let Err(WorldError::UnknownFloorPlan { name, examples }) =
                layouts.get(&raw.floor_plan)
            {
                return Err(line_err(
                    line,
                    format!(
                        "floor_plan: unknown {name:?}; valid ones include {}",
                        examples.join(", ")
                    ),
                ));
            }
            let mut objects = Vec::with_capacity(raw.object_poses.len());
            for (k, p) in raw.object_poses.into_iter().enumerate() {
                let known = layouts.knows_type(&p.object_type)
                    || options
                        .object_types
                        .as_ref()
                        .is_some_and(|t| t.knows(&p.object_type));
                if !known {
                    if options.unknown_types == UnknownTypes::Skip {
                        out.skipped += 1;
                        *out.skipped_types.entry(p.object_type).or_default() += 1;
                        continue;
                    }
                    return Err(WorldError::UnknownObjectType {
                        source_name: source_name.to_string(),
                        line,
                        object_type: p.object_type,
                        with_table: options.object_types.is_some(),
                    });
                }
                let position = p.position.point().ok_or_else(|| {
                    line_err(line, format!("object_poses[{k}].position is not finite"))
                })?;
                objects.push(PlacedObject {
                    name: p.object_name,
                    object_type: p.object_type,
                    position,
                });
            }
            out.by_plan
                .entry(raw.floor_plan.clone())
                .or_default()
                .push(out.trials.len());
            out.trials.push(Trial {
                trial_id: raw.trial_id,
                split: raw.split.unwrap_or_default(),
                floor_plan: raw.floor_plan,
                objects,
                line,
            });
        }
        Ok(out)
    }

    pub fn len(&self) -> usize {
        self.trials.len()
    }

    /// Objects dropped for an unknown type ([`UnknownTypes::Skip`]); 0 otherwise.
    pub fn skipped(&self) -> usize {
        self.skipped
    }

    /// The dropped objects per unknown type, sorted by type.
    pub fn skipped_types(&self) -> &std::collections::BTreeMap<String, usize> {
        &self.skipped_types
    }

    pub fn is_empty(&self) -> bool {
        self.trials.is_empty()
    }

    /// All trials in file order.
    pub fn iter(&self) -> impl Iterator<Item = &Trial> {
        self.trials.iter()
    }

    /// The trials of one floor plan, in file order (empty when it has none).
    pub fn for_floor_plan<'a>(&'a self, name: &str) -> impl Iterator<Item = &'a Trial> + 'a {
        self.by_plan
            .get(name)
            .map(|v| v.as_slice())
            .unwrap_or(&[])
            .iter()
            .map(move |&i| &self.trials[i])
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) const LAYOUTS: &str = r#"{"source":"t","grid_size_m":0.25,"scenes":{
      "FloorPlan1":{"room_type":"kitchen","reachable_xz":[[0.0,0.0],[0.25,0.0],[0.5,0.0]],"object_types":["Apple","Mug"],
        "receptacles":[{"objectId":"CounterTop|+00.50|+00.90|+01.00","objectType":"CounterTop","position":{"x":0.5,"y":0.9,"z":1.0}}]}}}"#;

    fn layouts() -> Layouts {
        Layouts::from_reader(LAYOUTS.as_bytes(), "tiny").unwrap()
    }

    const GOOD: &str = r#"{"split":"train","trial_id":"t1","floor_plan":"FloorPlan1","object_poses":[{"objectName":"Apple_1","objectType":"Apple","position":{"x":0.5,"y":0.95,"z":1.0}}],"extra":1}"#;

    #[test]
    fn good_lines_load_and_group_by_floor_plan() {
        let text = format!("{GOOD}\n\n{}\n", GOOD.replace("t1", "t2"));
        let p = Placements::from_reader(text.as_bytes(), "x", &layouts()).unwrap();
        assert_eq!(p.len(), 2);
        let ids: Vec<_> = p
            .for_floor_plan("FloorPlan1")
            .map(|t| (t.trial_id.as_str(), t.line))
            .collect();
        assert_eq!(ids, [("t1", 1), ("t2", 3)]);
        assert_eq!(p.for_floor_plan("FloorPlan9").count(), 0);
    }

    #[test]
    fn bad_lines_name_line_and_problem() {
        let l = layouts();
        let cases = [
            (GOOD.replace("\"trial_id\":\"t1\",", ""), "trial_id"),
            (GOOD.replace("FloorPlan1", "FloorPlan77"), "FloorPlan77"),
            (
                GOOD.replace("\"objectType\":\"Apple\"", "\"objectType\":\"Spaceship\""),
                "Spaceship",
            ),
            (GOOD[..40].to_string(), "column"),
        ];
        for (bad, what) in cases {
            let text = format!("{GOOD}\n{bad}\n");
            let msg = Placements::from_reader(text.as_bytes(), "f.jsonl", &l)
                .unwrap_err()
                .to_string();
            assert!(msg.starts_with("f.jsonl line 2"), "{msg}");
            assert!(msg.contains(what), "{what} not in {msg}");
        }
    }

    const TYPES: &str = r#"{"source":"t","columns":[],"object_types":[
      {"objectType":"Apple","actionable_properties":["Pickupable"]},
      {"objectType":"Bottle","actionable_properties":["Pickupable","Fillable"]},
      {"objectType":"Blinds","actionable_properties":["Openable"]},
      {"objectType":"AppleSliced*","actionable_properties":["Pickupable"]}]}"#;

    fn with(object_type: &str, second: &str) -> String {
        let one = GOOD.replace(
            "\"objectType\":\"Apple\"",
            &format!("\"objectType\":\"{object_type}\""),
        );
        let two = GOOD.replace("t1", "t2").replace(
            "\"objectType\":\"Apple\"",
            &format!("\"objectType\":\"{second}\""),
        );
        format!("{GOOD}\n{one}\n{two}\n")
    }

    #[test]
    fn table_types_load_and_unknown_ones_fail_or_are_skipped() {
        let l = layouts();
        let table = ObjectTypes::from_json(TYPES, "types").unwrap();
        assert!(table.knows("AppleSliced") && !table.knows("Spaceship"));
        use crate::detector::SizeClass;
        assert_eq!(table.size_class("Bottle"), Some(SizeClass::Medium));
        assert_eq!(table.size_class("Blinds"), Some(SizeClass::Furniture));
        assert_eq!(table.size_class("Fridge"), Some(SizeClass::Furniture));
        assert_eq!(table.size_class("Spaceship"), None);
        // Default: Bottle is not a floor-plan type, so the load fails as before.
        let text = with("Bottle", "Apple");
        let e = Placements::from_reader(text.as_bytes(), "f", &l).unwrap_err();
        assert!(
            e.to_string().starts_with("f line 2") && e.to_string().contains("Bottle"),
            "{e}"
        );
        // With the table it loads.
        let opts = PlacementOptions {
            object_types: Some(table.clone()),
            ..PlacementOptions::default()
        };
        let p = Placements::from_reader_with(text.as_bytes(), "f", &l, &opts).unwrap();
        assert_eq!(p.len(), 3);
        assert_eq!(p.iter().nth(1).unwrap().objects[0].object_type, "Bottle");
        assert_eq!(p.skipped(), 0);
        // A type no table knows: an error naming line and type...
        let text = with("Bottle", "Spaceship");
        let e = Placements::from_reader_with(text.as_bytes(), "f", &l, &opts).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.starts_with("f line 3") && msg.contains("Spaceship"),
            "{msg}"
        );
        assert!(msg.contains("--skip-unknown-types"), "{msg}");
        // ... or skipped with a count.
        let skip = PlacementOptions {
            unknown_types: UnknownTypes::Skip,
            ..opts
        };
        let p = Placements::from_reader_with(text.as_bytes(), "f", &l, &skip).unwrap();
        assert_eq!((p.len(), p.skipped()), (3, 1));
        assert_eq!(p.skipped_types().get("Spaceship"), Some(&1));
        assert!(p.iter().nth(2).unwrap().objects.is_empty());
    }

    #[test]
    fn default_options_load_exactly_as_before() {
        let l = layouts();
        let text = format!("{GOOD}\n{}\n", GOOD.replace("t1", "t2"));
        let a = Placements::from_reader(text.as_bytes(), "x", &l).unwrap();
        let b =
            Placements::from_reader_with(text.as_bytes(), "x", &l, &PlacementOptions::default())
                .unwrap();
        assert_eq!(a.iter().collect::<Vec<_>>(), b.iter().collect::<Vec<_>>());
    }
}
