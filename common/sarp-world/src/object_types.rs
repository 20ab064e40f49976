//! The AI2-THOR object-types table (`ai2thor_object_types.json.gz`, schema in the data dir's
//! PROVENANCE.md): the 125 iTHOR types with their actionable properties. Placements from
//! another source than ALFRED may use types no ALFRED floor plan lists (Bottle, for example);
//! with this table they load ([`crate::placements::PlacementOptions`]).
//!
//! Size class of a type ([`ObjectTypes::size_class`]): the detector's own lists first
//! ([`crate::detector::size_class`], so every type the floor plans know keeps its class), then
//! the table: a `Pickupable` type is [`SizeClass::Medium`] (what the detector already uses for
//! any unlisted label, so its images are unchanged), anything else (fixtures such as Blinds or
//! Window) [`SizeClass::Furniture`]. Table names ending in `*` (`AppleSliced*`) are the type
//! without the star.

use crate::data_dir::{read_text_maybe_gz, DataDir};
use crate::detector::{size_class, SizeClass, FURNITURE, SMALL};
use crate::error::WorldError;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;

/// File name of the table in the data directory.
pub const OBJECT_TYPES_FILE: &str = "ai2thor_object_types.json.gz";

#[derive(Deserialize)]
struct RawFile {
    object_types: Vec<RawType>,
}

#[derive(Deserialize)]
struct RawType {
    #[serde(rename = "objectType")]
    object_type: String,
    #[serde(default)]
    actionable_properties: Vec<String>,
}

/// The object-types table: type name to whether it is pickupable.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ObjectTypes {
    pickupable: BTreeMap<String, bool>,
}

impl ObjectTypes {
    /// Reads the table (gzip-compressed if the name ends in `.gz`).
    pub fn load(path: &Path) -> Result<Self, WorldError> {
        let text = read_text_maybe_gz(path)?;
        Self::from_json(&text, &path.display().to_string())
    }

    /// The table of a data directory.
    pub fn load_from_dir(dir: &DataDir) -> Result<Self, WorldError> {
        Self::load(&dir.path().join(OBJECT_TYPES_FILE))
    }

    /// Parses the table's JSON; `source_name` only labels errors.
    pub fn from_json(text: &str, source_name: &str) -> Result<Self, WorldError> {
        let raw: RawFile = serde_json::from_str(text).map_err(|e| WorldError::BadObjectTypes {
            source_name: source_name.to_string(),
            message: format!("object-types table: {e}"),
        })?;
        Ok(Self::from_types(raw.object_types.into_iter().map(|t| {
            let p = t.actionable_properties.iter().any(|p| p == "Pickupable");
            (t.object_type, p)
        })))
    }

    /// A table from (type, pickupable) pairs.
    pub fn from_types(types: impl IntoIterator<Item = (String, bool)>) -> Self {
        let pickupable = types
            .into_iter()
            .map(|(t, p)| (t.trim_end_matches('*').to_string(), p))
            .collect();
        Self { pickupable }
    }

    pub fn knows(&self, object_type: &str) -> bool {
        self.pickupable.contains_key(object_type)
    }

    pub fn len(&self) -> usize {
        self.pickupable.len()
    }

    pub fn is_empty(&self) -> bool {
        self.pickupable.is_empty()
    }

    /// The size class of a type (module docs); `None` if neither the detector's lists nor
    /// the table know it.
    pub fn size_class(&self, object_type: &str) -> Option<SizeClass> {
        if FURNITURE.contains(&object_type) || SMALL.contains(&object_type) {
            return Some(size_class(object_type));
        }
        self.pickupable.get(object_type).map(|&p| {
            if p {
                SizeClass::Medium
            } else {
                SizeClass::Furniture
            }
        })
    }
}
