//! One trial of a floor plan as the simulator sees it: every receptacle and placed object with
//! its position, its waypoint and its ground-truth relation.

use crate::layout::{FloorPlan, RoomType};
use crate::placements::Trial;
use crate::support::{support_of, Predicate, NEAR_RADIUS_M};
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
        let recs: Vec<(&str, Point3<f64>)> = entities[..n_rec]
            .iter()
            .map(|e| (e.label.as_str(), e.position))
            .collect();
        let mut relations = Vec::new();
        for s in n_rec..entities.len() {
            let p = entities[s].position;
            if let Some((r, predicate)) = support_of(&p, &recs) {
                relations.push(SceneRelation {
                    subject: s,
                    predicate,
                    object: r,
                });
                continue;
            }
            let mut best: Option<(f64, usize)> = None;
            for (o, e) in entities.iter().enumerate() {
                let d = (e.position - p).norm();
                if o != s && d <= NEAR_RADIUS_M && best.is_none_or(|(bd, _)| d < bd) {
                    best = Some((d, o));
                }
            }
            if let Some((_, o)) = best {
                relations.push(SceneRelation {
                    subject: s,
                    predicate: Predicate::Near,
                    object: o,
                });
            }
        }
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
