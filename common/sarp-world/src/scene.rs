//! One trial of a floor plan as the simulator sees it: every receptacle and placed object with
//! its position, its waypoint and its ground-truth relation.

use crate::layout::{FloorPlan, RoomType};
use crate::placements::Trial;
use crate::support::{self, Predicate};
use crate::waypoints::WaypointMap;
use nalgebra::Point3;
use std::collections::BTreeSet;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum EntityKind {
    Receptacle,
    /// A pickupable or moveable object placed by the trial.
    Object,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Entity {
    /// objectId for receptacles, objectName for objects.
    pub key: String,
    pub label: String,
    pub position: Point3<f64>,
    pub kind: EntityKind,
    /// The waypoint it belongs to ([`WaypointMap::assign`]); `None`: no waypoint sees it.
    pub waypoint: Option<usize>,
}

/// `entities[subject] predicate entities[object]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SceneRelation {
    pub subject: usize,
    pub predicate: Predicate,
    pub object: usize,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    pub floor_plan: String,
    pub room_type: RoomType,
    pub trial_id: Option<String>,
    /// Receptacles first (in floor plan order), then the trial's objects (in file order).
    pub entities: Vec<Entity>,
    pub relations: Vec<SceneRelation>,
    /// The labels that can appear in this scene (floor plan types, receptacle and object types),
    /// sorted: the pool false positives are drawn from.
    pub labels: Vec<String>,
}

impl Scene {
    /// Builds a trial's scene (or the bare floor plan for `trial = None`).
    pub fn new(plan: &FloorPlan, waypoints: &WaypointMap, trial: Option<&Trial>) -> Self {
        let mut entities: Vec<Entity> = plan
            .receptacles
            .iter()
            .map(|r| Entity {
                key: r.object_id.clone(),
                label: r.object_type.clone(),
                position: r.position,
                kind: EntityKind::Receptacle,
                waypoint: waypoints.assign(&r.position),
            })
            .collect();
        let n_rec = entities.len();
        if let Some(t) = trial {
            entities.extend(t.objects.iter().map(|o| Entity {
                key: o.name.clone(),
                label: o.object_type.clone(),
                position: o.position,
                kind: EntityKind::Object,
                waypoint: waypoints.assign(&o.position),
            }));
        }
        let things: Vec<(&str, Point3<f64>, bool)> = entities
            .iter()
            .enumerate()
            .map(|(i, e)| (e.label.as_str(), e.position, i < n_rec))
            .collect();
        let relations = support::relations(&things)
            .into_iter()
            .map(|(subject, predicate, object)| SceneRelation {
                subject,
                predicate,
                object,
            })
            .collect();
        let labels: BTreeSet<String> = plan
            .object_types
            .iter()
            .cloned()
            .chain(entities.iter().map(|e| e.label.clone()))
            .collect();
        Self {
            floor_plan: plan.name.clone(),
            room_type: plan.room_type,
            trial_id: trial.map(|t| t.trial_id.clone()),
            entities,
            relations,
            labels: labels.into_iter().collect(),
        }
    }

    /// Indices of the placed objects that are valid search targets (some waypoint sees them).
    pub fn targets(&self) -> impl Iterator<Item = usize> + '_ {
        self.entities
            .iter()
            .enumerate()
            .filter(|(_, e)| e.kind == EntityKind::Object && e.waypoint.is_some())
            .map(|(i, _)| i)
    }

    /// Where instances of `label` are: the sorted, distinct waypoints of its entities.
    pub fn waypoints_of(&self, label: &str) -> Vec<usize> {
        let set: BTreeSet<usize> = self
            .entities
            .iter()
            .filter(|e| e.label == label)
            .filter_map(|e| e.waypoint)
            .collect();
        set.into_iter().collect()
    }
}
