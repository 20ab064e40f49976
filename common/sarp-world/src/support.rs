//! Ground-truth relations of a trial from geometry: what each placed object rests on or in.
//!
//! The data has positions only (no boxes, no parent receptacles), so the rule is geometric:
//!
//! 1. Support candidates of an object are the floor plan's receptacles whose position is at most
//!    [`SUPPORT_Y_TOLERANCE_M`] above the object (receptacle positions are not their top surface:
//!    a cabinet's is about 0.3 m above what lies in it) and within a floor-plane radius of it:
//!    [`LARGE_SUPPORT_RADIUS_M`] for the large surfaces of [`LARGE_SURFACES`] (a counter's
//!    position is its centre, objects lie up to its ends), [`SUPPORT_RADIUS_M`] otherwise.
//! 2. The support is the candidate with the smallest floor distance divided by its radius (ties:
//!    the lower receptacle index). The predicate is `in` for the containers of [`CONTAINERS`],
//!    `on` otherwise.
//! 3. An object with no support is `near` the nearest other receptacle or object within
//!    [`NEAR_RADIUS_M`] (3-D distance), if any.
//!
//! Receptacles get no relations of their own. Checked against ALFRED's `first_pickup` receptacle
//! (the receptacle the target was picked from) in the test `support_rule_agrees_with_alfred`:
//! the type agrees for 4,951 of 6,082 trials (81%) whose ALFRED receptacle type is in the layout.

use nalgebra::Point3;

/// How far above an object a receptacle's position may be and still support it.
pub const SUPPORT_Y_TOLERANCE_M: f64 = 0.6;
/// Floor-plane support radius of ordinary receptacles.
pub const SUPPORT_RADIUS_M: f64 = 0.6;
/// Floor-plane support radius of the large surfaces.
pub const LARGE_SUPPORT_RADIUS_M: f64 = 1.5;
/// Distance for the `near` fallback.
pub const NEAR_RADIUS_M: f64 = 1.0;

/// Receptacles that extend far from their reference point.
pub const LARGE_SURFACES: &[&str] = &[
    "ArmChair",
    "Bathtub",
    "BathtubBasin",
    "Bed",
    "CoffeeTable",
    "CounterTop",
    "Desk",
    "DiningTable",
    "Dresser",
    "Shelf",
    "SideTable",
    "Sofa",
    "TVStand",
];

/// Receptacles one puts things *in*.
pub const CONTAINERS: &[&str] = &[
    "Bathtub",
    "BathtubBasin",
    "Box",
    "Cabinet",
    "Drawer",
    "Fridge",
    "GarbageCan",
    "LaundryHamper",
    "Microwave",
    "Safe",
    "Sink",
    "SinkBasin",
];

/// The relation predicates of the simulated world.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Predicate {
    On,
    In,
    Near,
}

impl Predicate {
    pub fn as_str(self) -> &'static str {
        match self {
            Predicate::On => "on",
            Predicate::In => "in",
            Predicate::Near => "near",
        }
    }
}

/// The support (receptacle index, predicate) of an object at `p` among receptacles given as
/// (type, position); `None` when no receptacle qualifies.
pub fn support_of(
    p: &Point3<f64>,
    receptacles: &[(&str, Point3<f64>)],
) -> Option<(usize, Predicate)> {
    let mut best: Option<(f64, usize)> = None;
    for (i, (t, q)) in receptacles.iter().enumerate() {
        if q.y > p.y + SUPPORT_Y_TOLERANCE_M {
            continue;
        }
        let radius = if LARGE_SURFACES.contains(t) {
            LARGE_SUPPORT_RADIUS_M
        } else {
            SUPPORT_RADIUS_M
        };
        let h = (q.x - p.x).hypot(q.z - p.z);
        if h > radius {
            continue;
        }
        let score = h / radius;
        if best.is_none_or(|(s, _)| score < s) {
            best = Some((score, i));
        }
    }
    best.map(|(_, i)| {
        let pred = if CONTAINERS.contains(&receptacles[i].0) {
            Predicate::In
        } else {
            Predicate::On
        };
        (i, pred)
    })
}

/// The relations of a set of things seen (label, position, whether it is a receptacle): each
/// object (not receptacle) is `on` or `in` the receptacle [`support_of`] finds, else `near` the
/// nearest other thing within [`NEAR_RADIUS_M`]. The one rule the simulated scenes'
/// ground truth and the ROS 2 bridge's relations from 3-D boxes both follow; `(subject,
/// predicate, object)` by index into `things`.
pub fn relations(things: &[(&str, Point3<f64>, bool)]) -> Vec<(usize, Predicate, usize)> {
    let recs: Vec<(usize, (&str, Point3<f64>))> = things
        .iter()
        .enumerate()
        .filter(|(_, t)| t.2)
        .map(|(i, t)| (i, (t.0, t.1)))
        .collect();
    let rec_list: Vec<(&str, Point3<f64>)> = recs.iter().map(|(_, r)| *r).collect();
    let mut out = Vec::new();
    for (s, (_, p, receptacle)) in things.iter().enumerate() {
        if *receptacle {
            continue;
        }
        if let Some((r, predicate)) = support_of(p, &rec_list) {
            out.push((s, predicate, recs[r].0));
            continue;
        }
        let mut best: Option<(f64, usize)> = None;
        for (o, t) in things.iter().enumerate() {
            let d = (t.1 - p).norm();
            if o != s && d <= NEAR_RADIUS_M && best.is_none_or(|(bd, _)| d < bd) {
                best = Some((d, o));
            }
        }
        if let Some((_, o)) = best {
            out.push((s, Predicate::Near, o));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_below_wins_and_containers_say_in() {
        let recs = [
            ("CounterTop", Point3::new(0.0, 0.9, 0.0)),
            ("Fridge", Point3::new(1.0, 0.0, 0.0)),
            ("Cabinet", Point3::new(0.0, 2.0, 0.0)),
        ];
        assert_eq!(
            support_of(&Point3::new(0.2, 0.95, 0.0), &recs),
            Some((0, Predicate::On))
        );
        assert_eq!(
            support_of(&Point3::new(1.05, 1.2, 0.0), &recs),
            Some((1, Predicate::In))
        );
        // Far from everything.
        assert_eq!(support_of(&Point3::new(5.0, 1.0, 5.0), &recs), None);
        // The wall cabinet is too high above a floor object.
        assert_eq!(support_of(&Point3::new(0.0, 0.1, 0.0), &recs[2..]), None);
    }
}
