//! A room's type read off the labels seen in it: what the room-type prior needs in a building
//! whose rooms are not labelled (a user's site may give no types, and a fleet's graph holds
//! what the robots saw in each room).
//!
//! The reading is naive Bayes over presence, learnt from floor plans (the training split's,
//! never the rooms being read): for each room type, the share of its floor plans in which a
//! label occurs (a receptacle, or an object of any of its placements), smoothed by one half
//! so that a label never seen in a type counts against it without ruling it out. A room's
//! distinct labels each add the log of their share; labels no floor plan holds say nothing,
//! and what was not seen is not evidence (a robot does not see everything).

use crate::layout::{FloorPlan, RoomType};
use crate::world::World;
use std::collections::{BTreeMap, BTreeSet};

/// Reads room types off labels (see the module doc).
#[derive(Debug, Clone, Default)]
pub struct RoomTypeReader {
    /// label -> per room type (in `RoomType::ALL` order): floor plans holding it.
    holding: BTreeMap<String, [usize; 4]>,
    /// Floor plans per room type.
    plans: [usize; 4],
}

fn index(t: RoomType) -> usize {
    RoomType::ALL.iter().position(|&r| r == t).unwrap_or(0)
}

impl RoomTypeReader {
    /// Learns from `plans` of `world` (their receptacles and their placements' objects).
    pub fn learn<'a>(world: &World, plans: impl IntoIterator<Item = &'a FloorPlan>) -> Self {
        let mut r = Self::default();
        for plan in plans {
            let t = index(plan.room_type);
            r.plans[t] += 1;
            let mut labels: BTreeSet<&str> = plan
                .receptacles
                .iter()
                .map(|x| x.object_type.as_str())
                .collect();
            for trial in world.trials(&plan.name) {
                labels.extend(trial.objects.iter().map(|o| o.object_type.as_str()));
            }
            for l in labels {
                r.holding.entry(l.to_owned()).or_default()[t] += 1;
            }
        }
        r
    }

    /// The log-score of each room type (in `RoomType::ALL` order) for a room whose labels are
    /// `labels` (repeats count once).
    pub fn scores<'a>(&self, labels: impl IntoIterator<Item = &'a str>) -> [f64; 4] {
        let distinct: BTreeSet<&str> = labels.into_iter().collect();
        let mut s = [0.0; 4];
        for l in distinct {
            let Some(h) = self.holding.get(l) else {
                continue;
            };
            for t in 0..4 {
                s[t] += ((h[t] as f64 + 0.5) / (self.plans[t] as f64 + 1.0)).ln();
            }
        }
        s
    }

    /// The most likely type of a room whose labels are `labels`; `None` when no label is one
    /// the floor plans hold (nothing to read).
    pub fn read<'a>(&self, labels: impl IntoIterator<Item = &'a str>) -> Option<RoomType> {
        let labels: Vec<&str> = labels.into_iter().collect();
        if !labels.iter().any(|l| self.holding.contains_key(*l)) {
            return None;
        }
        let s = self.scores(labels);
        let best = (0..4).max_by(|&a, &b| s[a].total_cmp(&s[b]).then(b.cmp(&a)))?;
        Some(RoomType::ALL[best])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reader() -> RoomTypeReader {
        // Two kitchens with a fridge, one with a toaster; one bathroom with a toilet; a mug in
        // both kinds.
        let mut r = RoomTypeReader {
            plans: [2, 0, 0, 1],
            ..RoomTypeReader::default()
        };
        r.holding.insert("Fridge".into(), [2, 0, 0, 0]);
        r.holding.insert("Toaster".into(), [1, 0, 0, 0]);
        r.holding.insert("Toilet".into(), [0, 0, 0, 1]);
        r.holding.insert("Mug".into(), [2, 0, 0, 1]);
        r
    }

    #[test]
    fn a_room_is_the_type_its_labels_say_and_unknown_labels_say_nothing() {
        let r = reader();
        assert_eq!(r.read(["Fridge", "Mug"]), Some(RoomType::Kitchen));
        assert_eq!(r.read(["Toilet", "Mug", "Mug"]), Some(RoomType::Bathroom));
        assert_eq!(r.read(["Spaceship"]), None);
        assert_eq!(r.read([]), None);
        // A type no floor plan had scores by the floor alone: never above a fitting one.
        let s = r.scores(["Toilet"]);
        assert!(s[3] > s[0] && s[3] > s[1], "{s:?}");
        // Repeats count once.
        assert_eq!(r.scores(["Mug", "Mug"]), r.scores(["Mug"]));
    }
}
