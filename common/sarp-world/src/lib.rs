//! The AI2-THOR world of the SARP simulation: floor plans, trial placements, search waypoints,
//! ground-truth relations, simulated perception, the train/eval split and the dataset `D`.
//!
//! * [`data_dir`]: finding the read-only data directory (flag, `SARP_DATA_DIR`, `../shared/data`).
//! * [`layout`] / [`placements`]: the 120 iTHOR floor plans and ALFRED's 8,051 trial placements.
//! * [`waypoints`]: search locations covering every receptacle, adjacency, grid distances,
//!   assignment of objects to waypoints ([`grid`] holds the reachable-grid graph).
//! * [`support`]: the geometric on/in/near rule; [`scene`]: a trial's entities and relations.
//! * [`detector`]: the simulated scene-graph network; [`rates`]: its measured per-class TPR/FPR.
//! * [`split`]: the fixed held-out floor plans; [`dataset`]: `D` from training local views.
//! * [`building`]: made buildings of several floor plans; [`site`]: a user's own building,
//!   from a file.
//! * [`world`]: all of it loaded together, waypoints cached per floor plan, and the site this
//!   process holds.

pub mod building;
pub mod data_dir;
pub mod dataset;
pub mod detector;
pub mod error;
mod grid;
pub mod layout;
pub mod object_types;
pub mod placements;
pub mod rates;
pub mod room_reader;
pub mod scene;
pub mod search_map;
pub mod site;
pub mod split;
pub mod support;
pub mod task_scene;
pub mod waypoints;
pub mod world;

pub use building::{Building, BuildingMap, BuildingName};
pub use data_dir::DataDir;
pub use dataset::{build_dataset, write_dataset, DatasetConfig, Image};
pub use detector::{
    camera_pose, yolo_group_rates, yolo_rates, DetectorModel, DetectorRegime, SizeClass, YoloGroup,
    YOLO_RATES,
};
pub use error::WorldError;
pub use layout::{FloorPlan, Layouts, Receptacle, RoomType};
pub use object_types::{ObjectTypes, OBJECT_TYPES_FILE};
pub use placements::{PlacedObject, PlacementOptions, Placements, Trial, UnknownTypes};
pub use rates::{measure_rates, target_detected_at, ClassRates};
pub use room_reader::RoomTypeReader;
pub use scene::{Entity, EntityKind, Scene, SceneRelation};
pub use search_map::SearchMap;
pub use site::{Site, SiteMap, SiteName};
pub use split::{eval_floor_plans, split_of, Split};
pub use support::Predicate;
pub use task_scene::TaskScene;
pub use waypoints::{WaypointMap, VISIBILITY_M};
pub use world::{WaypointMode, World};
