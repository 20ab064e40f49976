//! Fusion of local scene graphs into one global graph with object-instance hashing.
//!
//! A detection's camera-frame centroid is moved to the world with the image's pose
//! (`pose * centroid`). Instances are indexed by (label, column), a column being the world
//! position's floor coordinates (x, z) divided by [`FusionConfig::cell_size_m`] and floored. A
//! detection matches the nearest instance of its label within [`FusionConfig::match_radius_m`]
//! (a 3-D distance) found in its own column or the neighbouring ones (as many rings as the
//! radius needs, so a detection just across a boundary still finds its instance); an instance
//! matches at most one detection per image,
//! since one image cannot show one object twice. With no match it becomes a new instance.
//!
//! Defaults: match radius 0.5 m, about the camera's position error (depth noise and pose error
//! of a few decimetres) while staying below the usual spacing of two objects of one type (two
//! mugs on a counter are rarely closer); cell 1.0 m, twice the radius, so that a detection
//! probes the 2 x 2 columns its radius overlaps (on a large graph each probe is a cache miss).
//! The cell size changes only the cost: any cell finds the same match.
//!
//! An instance keeps its observation count, the running mean of its matched positions and the
//! sorted robots that saw it. Relations between detections become relations between their
//! instances, counted once per image that shows them. The version goes up by one for every
//! fused image that changed something; the returned [`GraphDelta`] holds the new full state of
//! every instance and relation it touched, so a follower that applies the deltas in order
//! (or starts from a snapshot) holds exactly the leader's graph.
//!
//! Ids are assigned 0, 1, 2, ... in order of creation; matching breaks distance ties by the
//! lower id. Fusion is therefore deterministic given the order of the local graphs.
//!
//! Forgetting ([`FusionConfig::forget_after_images`]): an instance seen in one image and not
//! matched again in the next `W` fused images (of any robot) is removed with its relations, and
//! the delta of the image that removed it lists it in `removed`. Most such instances are the
//! detector's false positives, which otherwise grow the graph without bound (the 300-round
//! soak grew to 4,778 instances); an object seen twice stays. The clock is the count of images
//! fused since the graph was built or restored: after a restore (snapshot, store) every
//! instance seen once gets a whole window from then, since a snapshot carries no clock.
//!
//! Forgetting by misses ([`FusionConfig::misses`], [`MissForgetting`]): seen-once forgetting
//! removes only the first layer of false positives. Over hundreds of visits to the same
//! waypoints, new false positives land within the match radius of old ones and become
//! instances seen many times (the 300-round soak without it: 3,121 instances seen 8 times or
//! more). So each instance also carries an existence score, a sequential log-likelihood ratio
//! of "a real object" (detected with at least [`MissForgetting::real_hit_rate`] per image that
//! has it in view) against "a false positive" (matched again only by chance, at most
//! [`MissForgetting::false_hit_rate`] per image). Every fused image whose camera has the
//! instance in view (floor-plane distance at most `view_range_m - edge_margin_m` from the
//! camera: the paper's 360-degree camera) adds `ln(p_real / p_false)` if it matched the
//! instance and `ln((1 - p_real) / (1 - p_false))` if it did not. The score is capped at
//! `+evidence` (so an object taken away is forgotten after a bounded number of misses, too)
//! and the instance is removed when it falls to `-evidence`. With the defaults a false
//! positive goes after 26 images that view it without matching it; a real object at the lowest
//! detector rate (YOLO's ScrubBrush, 0.29) that was confirmed once needs about 52 misses in a
//! row, a chance under 1e-7. The cost per image is the instances in view (a floor-column
//! index), not the graph's size. The score is the leader's own: it is not on the wire, and
//! after a restore it starts at `min(evidence, (observations - 1) * ln(p_real / p_false))`.

use crate::error::FusionError;
use crate::stamp::{Edits, Stamp};
use crate::tables::{ColumnList, FastMap, IdList, Instances, LabelTriplet, RelKey, Slot, Standing};
use nalgebra::Point3;
use sarp_wire::{GraphDelta, GraphSnapshot, Instance, InstanceRelation, LocalSceneGraph};
use std::collections::{BTreeSet, VecDeque};

pub const DEFAULT_CELL_SIZE_M: f64 = 1.0;
pub const DEFAULT_MATCH_RADIUS_M: f64 = 0.5;
/// Most detections (and relations) one image may hold: a real detector gives tens; an image
/// with more is refused rather than grow the graph by thousands of instances at once.
pub const MAX_DETECTIONS_PER_IMAGE: usize = 1024;
/// Largest world coordinate (metres) a fused position may have: a building is tens of metres.
pub const MAX_WORLD_COORDINATE_M: f64 = 1.0e5;
/// Images after which an instance seen once is forgotten: about 100 rounds of a 20-robot fleet,
/// far longer than one search (tens of images), short enough that a fleet's graph stops
/// growing from false positives within a long deployment.
pub const DEFAULT_FORGET_AFTER_IMAGES: u64 = 2000;

/// Forgetting by misses: the detector model behind the existence score (module docs). The
/// defaults are the simulated detector's: a 360-degree camera seeing 1.5 m in the floor plane
/// (the paper's), the lowest true-positive rate of the YOLO regime (0.294, rounded down) and
/// the Ideal regime's false-positive rate per label and image (0.02, an upper bound on the
/// chance that a false positive is matched again).
#[derive(Debug, Clone, PartialEq)]
pub struct MissForgetting {
    /// Floor-plane radius around the camera within which the detector sees every object. A
    /// camera with a narrower field of view must set a range it covers in every direction, or
    /// turn this off: an object it cannot see would count misses.
    pub view_range_m: f64,
    /// Instances within this distance of the view's edge count neither hits nor misses: their
    /// fused position is a few centimetres off the object's.
    pub edge_margin_m: f64,
    /// The lowest per-image detection rate of a real object in view.
    pub real_hit_rate: f64,
    /// The highest rate at which a false positive is matched again by chance.
    pub false_hit_rate: f64,
    /// The log-likelihood ratio at which an instance is forgotten (at `-evidence`) and its cap
    /// (`+evidence`); `ln(1000)` by default.
    pub evidence: f64,
}

impl Default for MissForgetting {
    fn default() -> Self {
        Self {
            view_range_m: DEFAULT_VIEW_RANGE_M,
            edge_margin_m: 0.05,
            real_hit_rate: 0.25,
            false_hit_rate: 0.02,
            evidence: 1000f64.ln(),
        }
    }
}

impl MissForgetting {
    /// (score change on a hit, on a miss).
    fn weights(&self) -> (f64, f64) {
        (
            (self.real_hit_rate / self.false_hit_rate).ln(),
            ((1.0 - self.real_hit_rate) / (1.0 - self.false_hit_rate)).ln(),
        )
    }

    fn check(&self) -> Result<(), FusionError> {
        let p = |v: f64| v > 0.0 && v < 1.0;
        if !(self.view_range_m.is_finite() && self.view_range_m > 0.0) {
            return Err(FusionError::BadConfig(format!(
                "misses.view_range_m {} must be positive",
                self.view_range_m
            )));
        }
        if !(self.edge_margin_m >= 0.0 && self.edge_margin_m < self.view_range_m) {
            return Err(FusionError::BadConfig(format!(
                "misses.edge_margin_m {} must be at least 0 and below view_range_m {}",
                self.edge_margin_m, self.view_range_m
            )));
        }
        if !(p(self.real_hit_rate) && p(self.false_hit_rate))
            || self.false_hit_rate >= self.real_hit_rate
        {
            return Err(FusionError::BadConfig(format!(
                "misses: false_hit_rate {} and real_hit_rate {} must be in (0, 1), the false one below the real one",
                self.false_hit_rate, self.real_hit_rate
            )));
        }
        if !(self.evidence.is_finite() && self.evidence > 0.0) {
            return Err(FusionError::BadConfig(format!(
                "misses.evidence {} must be positive",
                self.evidence
            )));
        }
        if self.view_range_m > 100.0 {
            return Err(FusionError::BadConfig(format!(
                "misses.view_range_m {} is over 100 m",
                self.view_range_m
            )));
        }
        Ok(())
    }
}

/// The simulated camera's range in the floor plane (the paper's 1.5 m).
pub const DEFAULT_VIEW_RANGE_M: f64 = 1.5;

#[derive(Debug, Clone, PartialEq)]
pub struct FusionConfig {
    pub cell_size_m: f64,
    pub match_radius_m: f64,
    /// Detections scoring below this are ignored.
    pub min_score: f32,
    /// Forget an instance seen once when this many images were fused after its own without
    /// matching it again; `None` keeps every instance for ever.
    pub forget_after_images: Option<u64>,
    /// Forget an instance that images viewing it keep missing (module docs); `None` counts no
    /// misses.
    pub misses: Option<MissForgetting>,
}

impl Default for FusionConfig {
    fn default() -> Self {
        Self {
            cell_size_m: DEFAULT_CELL_SIZE_M,
            match_radius_m: DEFAULT_MATCH_RADIUS_M,
            min_score: 0.0,
            forget_after_images: Some(DEFAULT_FORGET_AFTER_IMAGES),
            misses: Some(MissForgetting::default()),
        }
    }
}

impl FusionConfig {
    fn check(&self) -> Result<(), FusionError> {
        let ok = |v: f64| v.is_finite() && v > 0.0;
        if !ok(self.cell_size_m) || !ok(self.match_radius_m) {
            return Err(FusionError::BadConfig(format!(
                "cell_size_m {} and match_radius_m {} must be positive",
                self.cell_size_m, self.match_radius_m
            )));
        }
        if self.match_radius_m / self.cell_size_m > 16.0 {
            return Err(FusionError::BadConfig(
                "match_radius_m is more than 16 cells: raise cell_size_m".into(),
            ));
        }
        if self.forget_after_images == Some(0) {
            return Err(FusionError::BadConfig(
                "forget_after_images must be at least 1 (or off)".into(),
            ));
        }
        if let Some(m) = &self.misses {
            m.check()?;
        }
        Ok(())
    }
}

/// What [`GlobalGraph::apply_delta`] did with a delta.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Applied {
    Applied,
    /// The graph already is at or past the delta's version (a duplicate or an empty delta).
    AlreadyHad,
}

/// What a follower must do with a leader's delta ([`GlobalGraph::follow`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Followed {
    /// Applied: the follower is at the delta's version.
    Applied,
    /// Nothing to do (a duplicate, a delta the follower's snapshot already held, an empty
    /// delta, the leader announcing the version the follower is at).
    AlreadyHad,
    /// The follower must fetch the leader's snapshot: it missed deltas (a gap), or the leader
    /// announced another version after a restart. With `leader_behind` the leader is at an
    /// older version than the follower (it restarted without some of its state) and the
    /// snapshot replaces the follower's graph even though it is older.
    Resync { leader_behind: bool },
}

/// A floor column of cells: (x, z).
type Column = [i64; 2];

/// The global scene graph.
#[derive(Debug, Clone)]
pub struct GlobalGraph {
    config: FusionConfig,
    version: u64,
    next_id: u64,
    instances: Instances,
    /// Instances by interned label, then floor column: a detection probes the columns its
    /// match radius overlaps ([`Self::columns_within`]) and measures the 3-D distance to what
    /// they hold.
    index: Vec<FastMap<Column, IdList>>,
    /// Instances by floor column with their labels and floor positions, for the ones a
    /// camera has in view and the labels near a waypoint; a column once occupied keeps its
    /// entry (and its last edit) when it empties.
    columns: FastMap<Column, ColumnList>,
    /// Images fused since the graph was built or restored: forgetting's clock.
    images: u64,
    /// Instances seen once, with the image that created them, oldest first. Built when the
    /// graph first fuses (a follower keeps none).
    once: Option<VecDeque<(u64, u64)>>,
    /// Existence scores (module docs), built when the graph first fuses with
    /// [`FusionConfig::misses`] on (a follower keeps none).
    existence: Option<FastMap<u64, f64>>,
    forgotten: u64,
    /// Of `forgotten`, the instances removed by misses.
    forgotten_by_misses: u64,
    /// Where the instances last changed, for readers that keep what they read ([`Stamp`]).
    edits: Edits,
}

impl GlobalGraph {
    pub fn new(config: FusionConfig) -> Result<Self, FusionError> {
        config.check()?;
        Ok(Self {
            config,
            version: 0,
            next_id: 0,
            instances: Instances::default(),
            index: Vec::new(),
            columns: FastMap::default(),
            images: 0,
            once: None,
            existence: None,
            forgotten: 0,
            forgotten_by_misses: 0,
            edits: Edits::default(),
        })
    }

    /// A follower (or restarted service) starting from a snapshot.
    pub fn from_snapshot(
        snapshot: &GraphSnapshot,
        config: FusionConfig,
    ) -> Result<Self, FusionError> {
        let mut g = Self::new(config)?;
        let delta = GraphDelta {
            base_version: 0,
            version: snapshot.version,
            source_robot: String::new(),
            source_seq: 0,
            instances: snapshot.instances.clone(),
            relations: snapshot.relations.clone(),
            removed: Vec::new(),
        };
        g.check_delta(&delta, "snapshot")?;
        g.write_delta(&delta);
        g.version = snapshot.version;
        Ok(g)
    }

    pub fn config(&self) -> &FusionConfig {
        &self.config
    }

    pub fn version(&self) -> u64 {
        self.version
    }

    pub fn len(&self) -> usize {
        self.instances.len()
    }

    pub fn is_empty(&self) -> bool {
        self.instances.len() == 0
    }

    /// Instances this graph removed by forgetting (as a leader, since it was built).
    pub fn forgotten(&self) -> u64 {
        self.forgotten
    }

    /// Of [`Self::forgotten`], the instances removed because images viewing them kept missing
    /// them.
    pub fn forgotten_by_misses(&self) -> u64 {
        self.forgotten_by_misses
    }

    /// Relations in the graph.
    pub fn relation_count(&self) -> usize {
        self.instances.relation_count()
    }

    /// Instances by ascending id (built for the caller: the graph keeps them interned).
    pub fn instances(&self) -> impl Iterator<Item = Instance> + '_ {
        self.instances
            .iter()
            .map(|(id, slot)| self.instances.wire(id, slot))
    }

    pub fn instance(&self, id: u64) -> Option<Instance> {
        let slot = self.instances.get(id)?;
        Some(self.instances.wire(id, slot))
    }

    /// Relations by (subject, predicate, object).
    pub fn relations(&self) -> impl Iterator<Item = InstanceRelation> + '_ {
        self.instances
            .relations_sorted()
            .into_iter()
            .map(|(k, n)| self.instances.wire_relation(k, n))
    }

    fn column(&self, p: &Point3<f64>) -> Column {
        let c = |v: f64| floor(v / self.config.cell_size_m);
        [c(p.x), c(p.z)]
    }

    /// The first and last columns (x, z) of the floor square of half-side `radius_m` around
    /// `p`: every point within `radius_m` of `p` stands in one of them. With cells twice the
    /// radius that is 2 x 2 columns (3 x 3 with cells of the radius): each probe is a cache
    /// miss on a large graph. A hair wider than the radius, so rounding cannot drop a point
    /// exactly on it.
    fn columns_within(&self, p: &Point3<f64>, radius_m: f64) -> (Column, Column) {
        let r = radius_m * (1.0 + 1e-9) + 1e-9;
        let c = |v: f64| floor(v / self.config.cell_size_m);
        ([c(p.x - r), c(p.z - r)], [c(p.x + r), c(p.z + r)])
    }

    fn unindex(&mut self, id: u64) {
        if let Some(old) = self.instances.get(id) {
            let (label, position) = (old.label, old.position);
            self.unindex_at(id, label, &position);
        }
    }

    /// Removes `id` from the index entries of `label` at `position`.
    fn unindex_at(&mut self, id: u64, label: u32, position: &Point3<f64>) {
        let col = self.column(position);
        if let Some(by_column) = self.index.get_mut(label as usize) {
            if let Some(set) = by_column.get_mut(&col) {
                set.remove(id);
                if set.is_empty() {
                    by_column.remove(&col);
                }
            }
        }
        if let Some(list) = self.columns.get_mut(&col) {
            list.remove(id);
            list.edited = self.edits.next();
        }
    }

    /// Adds `id` to the index entries of `label` at `position`.
    fn index_at(&mut self, id: u64, label: u32, position: &Point3<f64>) {
        let col = self.column(position);
        let label = label as usize;
        if self.index.len() <= label {
            self.index.resize_with(label + 1, FastMap::default);
        }
        self.index[label].entry(col).or_default().insert(id);
        let list = self.columns.entry(col).or_default();
        list.put(Standing::new(id, label as u32, position));
        list.edited = self.edits.next();
    }

    /// Moves `id` to `position` within the column it stands in.
    fn stand(&mut self, id: u64, label: u32, position: &Point3<f64>) {
        let col = self.column(position);
        if let Some(list) = self.columns.get_mut(&col) {
            list.put(Standing::new(id, label, position));
            list.edited = self.edits.next();
        }
    }

    /// A re-sighting of instance `id` by `robot` at `w`: the running mean moves, the robot
    /// joins `seen_by`. In place; the index changes only if the instance left its column (the
    /// mean moves by centimetres: it rarely does).
    fn resight(&mut self, id: u64, w: &Point3<f64>, robot: u32) -> Option<u32> {
        let (from, observations) = self.instances.resight(id, w, robot)?;
        let slot = self.instances.get(id)?;
        let (to, label) = (slot.position, slot.label);
        if self.column(&from) != self.column(&to) {
            self.unindex_at(id, label, &from);
            self.index_at(id, label, &to);
        } else {
            self.stand(id, label, &to);
        }
        Some(observations)
    }

    /// Stores an instance's new state, replacing its old one.
    fn put(&mut self, id: u64, slot: Slot) {
        let unmoved = self.instances.get(id).is_some_and(|old| {
            old.label == slot.label && self.column(&old.position) == self.column(&slot.position)
        });
        if unmoved {
            self.stand(id, slot.label, &slot.position);
        } else {
            self.unindex(id);
            self.index_at(id, slot.label, &slot.position);
        }
        self.next_id = self.next_id.max(id + 1);
        self.instances.insert(id, slot);
    }

    /// Removes an instance and every relation it takes part in.
    fn remove_instance(&mut self, id: u64) {
        self.unindex(id);
        self.instances.remove(id);
        if let Some(e) = self.existence.as_mut() {
            e.remove(&id);
        }
    }

    /// The queue of instances seen once, built from the graph at the first fuse (after a
    /// restore every such instance gets a whole window from now).
    fn once_queue(&mut self) -> &mut VecDeque<(u64, u64)> {
        let images = self.images;
        let instances = &self.instances;
        self.once.get_or_insert_with(|| {
            instances
                .iter()
                .filter(|(_, i)| i.observations == 1)
                .map(|(id, _)| (images, id))
                .collect()
        })
    }

    /// Removes the instances whose window ran out at this image, sorted.
    fn forget(&mut self) -> Vec<u64> {
        let Some(window) = self.config.forget_after_images else {
            return Vec::new();
        };
        let images = self.images;
        let mut due = Vec::new();
        let once = self.once_queue();
        while let Some(&(at, id)) = once.front() {
            if images - at < window {
                break;
            }
            once.pop_front();
            due.push(id);
        }
        let mut removed: Vec<u64> = due
            .into_iter()
            .filter(|&id| self.instances.get(id).is_some_and(|i| i.observations == 1))
            .collect();
        removed.sort_unstable();
        for &id in &removed {
            self.remove_instance(id);
        }
        self.forgotten += removed.len() as u64;
        removed
    }

    /// The instances in view of a camera at `camera` for counting misses: floor-plane distance
    /// at most `view_range_m - edge_margin_m`, by ascending id.
    fn in_view(&self, camera: &Point3<f64>, m: &MissForgetting) -> Vec<u64> {
        self.ids_near(camera, m.view_range_m - m.edge_margin_m)
    }

    /// The instances whose floor-plane distance to `p` is at most `radius_m`, by ascending
    /// id: from the columns the radius overlaps, or from every instance when those columns
    /// outnumber the graph's occupied ones (a radius of kilometres).
    fn ids_near(&self, p: &Point3<f64>, radius_m: f64) -> Vec<u64> {
        let mut ids = Vec::new();
        self.for_each_near(p, radius_m, |s| ids.push(s.id));
        ids.sort_unstable();
        ids
    }

    /// Calls `f` with every instance whose floor-plane distance to `p` is at most `radius_m`,
    /// in no particular order: from the columns the radius overlaps, or from every instance
    /// when those columns outnumber the graph's occupied ones (a radius of kilometres).
    fn for_each_near(&self, p: &Point3<f64>, radius_m: f64, mut f: impl FnMut(&Standing)) {
        let (lo, hi) = self.columns_within(p, radius_m);
        let span = |a: i64, b: i64| (i128::from(b) - i128::from(a) + 1).max(0);
        let probes = span(lo[0], hi[0]) * span(lo[1], hi[1]);
        if probes > self.columns.len() as i128 {
            for (id, i) in self.instances.iter() {
                if near(&i.position, p, radius_m) {
                    f(&Standing::new(id, i.label, &i.position));
                }
            }
            return;
        }
        for x in lo[0]..=hi[0] {
            for z in lo[1]..=hi[1] {
                let Some(list) = self.columns.get(&[x, z]) else {
                    continue;
                };
                for s in list.iter() {
                    if near_floor(s.x, s.z, p, radius_m) {
                        f(s);
                    }
                }
            }
        }
    }

    /// The existence scores, built from the graph at the first fuse: an instance starts at
    /// what its sightings after the first say, with no misses counted (a snapshot has none).
    fn existence_scores(&mut self, m: &MissForgetting) -> &mut FastMap<u64, f64> {
        let (hit, _) = m.weights();
        let instances = &self.instances;
        self.existence.get_or_insert_with(|| {
            instances
                .iter()
                .map(|(id, i)| {
                    let s = f64::from(i.observations.saturating_sub(1)) * hit;
                    (id, s.min(m.evidence))
                })
                .collect()
        })
    }

    /// Scores the instances that were in view of this image (`viewed`, ids from before it)
    /// and removes those whose score fell to `-evidence`, sorted.
    fn forget_missed(&mut self, viewed: &[u64], claimed: &BTreeSet<u64>) -> Vec<u64> {
        let Some(m) = self.config.misses.clone() else {
            return Vec::new();
        };
        let (hit, miss) = m.weights();
        let scores = self.existence_scores(&m);
        let mut removed = Vec::new();
        for &id in viewed {
            let s = scores.entry(id).or_insert(0.0);
            *s = if claimed.contains(&id) {
                (*s + hit).min(m.evidence)
            } else {
                *s + miss
            };
            if *s <= -m.evidence {
                removed.push(id);
            }
        }
        for &id in &removed {
            self.remove_instance(id);
        }
        self.forgotten_by_misses += removed.len() as u64;
        self.forgotten += removed.len() as u64;
        removed
    }

    /// The nearest unclaimed instance of `label` within the match radius of `p`: every
    /// instance within the radius stands in one of the columns probed, and the distance is
    /// measured in 3-D.
    fn find_match(&self, label: u32, p: &Point3<f64>, claimed: &BTreeSet<u64>) -> Option<u64> {
        let (lo, hi) = self.columns_within(p, self.config.match_radius_m);
        let mut best: Option<(f64, u64)> = None;
        let by_column = self.index.get(label as usize)?;
        for x in lo[0]..=hi[0] {
            for z in lo[1]..=hi[1] {
                let Some(ids) = by_column.get(&[x, z]) else {
                    continue;
                };
                for &id in ids.iter() {
                    if claimed.contains(&id) {
                        continue;
                    }
                    let Some(inst) = self.instances.get(id) else {
                        continue;
                    };
                    let d = (inst.position - p).norm();
                    if d <= self.config.match_radius_m
                        && best.is_none_or(|(bd, bid)| d < bd || (d == bd && id < bid))
                    {
                        best = Some((d, id));
                    }
                }
            }
        }
        best.map(|(_, id)| id)
    }

    fn check_local(&self, g: &LocalSceneGraph) -> Result<(), FusionError> {
        let bad = |problem: String| FusionError::BadLocalGraph {
            robot: g.robot_id.clone(),
            seq: g.seq,
            problem,
        };
        let t = g.pose.translation.vector;
        let q = g.pose.rotation.quaternion().coords;
        if !(t.iter().all(|v| v.is_finite()) && q.iter().all(|v| v.is_finite())) {
            return Err(bad("pose is not finite".into()));
        }
        if (q.norm() - 1.0).abs() > 1e-3 {
            return Err(bad(format!(
                "pose rotation is not a unit quaternion (norm {})",
                q.norm()
            )));
        }
        if g.detections.len() > MAX_DETECTIONS_PER_IMAGE
            || g.relations.len() > MAX_DETECTIONS_PER_IMAGE
        {
            return Err(bad(format!(
                "{} detections and {} relations: more than {MAX_DETECTIONS_PER_IMAGE} in one image",
                g.detections.len(),
                g.relations.len()
            )));
        }
        for (i, d) in g.detections.iter().enumerate() {
            if !d.centroid_camera.iter().all(|v| v.is_finite()) {
                return Err(bad(format!(
                    "detections[{i}].centroid_camera is not finite"
                )));
            }
            let w = g.pose * d.centroid_camera;
            if w.iter().any(|v| v.abs() > MAX_WORLD_COORDINATE_M) {
                return Err(bad(format!(
                    "detections[{i}] is {:.3e} m away: beyond {MAX_WORLD_COORDINATE_M} m",
                    w.coords.amax()
                )));
            }
            if !d.score.is_finite() {
                return Err(bad(format!("detections[{i}].score is not finite")));
            }
        }
        let n = g.detections.len();
        for (i, r) in g.relations.iter().enumerate() {
            for (name, idx) in [("subject", r.subject), ("object", r.object)] {
                if idx as usize >= n {
                    return Err(bad(format!(
                        "relations[{i}].{name} = {idx} is out of range ({n} detections)"
                    )));
                }
            }
        }
        Ok(())
    }

    /// Fuses one local scene graph and returns what changed. A graph with nothing usable gives
    /// an empty delta with `version == base_version` (nothing to publish).
    pub fn fuse(&mut self, g: &LocalSceneGraph) -> Result<GraphDelta, FusionError> {
        self.check_local(g)?;
        let base_version = self.version;
        let forgetting = self.config.forget_after_images.is_some();
        if forgetting {
            // Built before the clock moves: a restored instance seen once gets W images.
            self.once_queue();
        }
        self.images += 1;
        let camera = Point3::from(g.pose.translation.vector);
        let viewed = match &self.config.misses {
            Some(m) => self.in_view(&camera, m),
            None => Vec::new(),
        };
        let mut claimed = BTreeSet::new();
        let mut det_inst: Vec<Option<u64>> = Vec::with_capacity(g.detections.len());
        let robot = self.instances.robots.intern(&g.robot_id);
        for d in &g.detections {
            if d.score < self.config.min_score {
                det_inst.push(None);
                continue;
            }
            let w = g.pose * d.centroid_camera;
            let label = self.instances.labels.intern(&d.label);
            let matched = self
                .find_match(label, &w, &claimed)
                .and_then(|id| Some((id, self.resight(id, &w, robot)?)));
            let (id, observations) = match matched {
                Some(m) => m,
                None => {
                    let id = self.next_id;
                    let slot = Slot::new(label, w, 1, std::iter::once(robot).collect());
                    self.put(id, slot);
                    (id, 1)
                }
            };
            claimed.insert(id);
            det_inst.push(Some(id));
            if forgetting && observations == 1 {
                let images = self.images;
                self.once_queue().push_back((images, id));
            }
        }
        let mut rel_keys: Vec<RelKey> = Vec::with_capacity(g.relations.len());
        for r in &g.relations {
            if let (Some(s), Some(o)) = (det_inst[r.subject as usize], det_inst[r.object as usize])
            {
                if s != o {
                    rel_keys.push((s, self.instances.predicates.intern(&r.predicate), o));
                }
            }
        }
        // Counted once per image, listed in the delta by (subject, predicate, object).
        rel_keys.sort_unstable_by(|a, b| self.instances.cmp_relations(a, b));
        rel_keys.dedup();
        let mut rel_counts = Vec::with_capacity(rel_keys.len());
        for &k in &rel_keys {
            // Both ends were matched in this image: they are in the graph.
            rel_counts.push(self.instances.count_relation(k).unwrap_or(1));
        }
        let mut removed = self.forget_missed(&viewed, &claimed);
        removed.extend(self.forget());
        removed.sort_unstable();
        if !claimed.is_empty() || !removed.is_empty() {
            self.version += 1;
        }
        Ok(GraphDelta {
            base_version,
            version: self.version,
            source_robot: g.robot_id.clone(),
            source_seq: g.seq,
            instances: claimed
                .iter()
                .filter_map(|&id| Some(self.instances.wire(id, self.instances.get(id)?)))
                .collect(),
            relations: rel_keys
                .into_iter()
                .zip(rel_counts)
                .map(|(k, n)| self.instances.wire_relation(k, n))
                .collect(),
            removed,
        })
    }

    fn check_delta(&self, d: &GraphDelta, what: &'static str) -> Result<(), FusionError> {
        let bad = |problem: String| FusionError::Inconsistent {
            what,
            version: d.version,
            problem,
        };
        for i in &d.instances {
            if !i.position.iter().all(|v| v.is_finite()) {
                return Err(bad(format!("instance {} has a non-finite position", i.id)));
            }
        }
        let in_delta: BTreeSet<u64> = d.instances.iter().map(|i| i.id).collect();
        for r in &d.relations {
            for id in [r.subject, r.object] {
                if !in_delta.contains(&id) && !self.instances.contains(id) {
                    return Err(bad(format!(
                        "relation {} {} {} names unknown instance {id}",
                        r.subject, r.predicate, r.object
                    )));
                }
            }
        }
        for &id in &d.removed {
            if !in_delta.contains(&id) && !self.instances.contains(id) {
                return Err(bad(format!("removes unknown instance {id}")));
            }
        }
        Ok(())
    }

    fn write_delta(&mut self, d: &GraphDelta) {
        for i in &d.instances {
            let slot = self.instances.slot(i);
            self.put(i.id, slot);
        }
        for r in &d.relations {
            let k = (
                r.subject,
                self.instances.predicates.intern(&r.predicate),
                r.object,
            );
            self.instances.set_relation(k, r.observations);
        }
        for &id in &d.removed {
            self.remove_instance(id);
        }
        // A follower keeps no forgetting queue or scores; should it ever fuse, it builds them
        // afresh.
        self.once = None;
        self.existence = None;
    }

    /// Applies a leader's delta. Deltas must come in order: one whose base is not this graph's
    /// version is a gap (the follower missed some) and is refused, so the caller fetches a
    /// snapshot; one already applied is ignored.
    pub fn apply_delta(&mut self, d: &GraphDelta) -> Result<Applied, FusionError> {
        if d.version <= self.version {
            return Ok(Applied::AlreadyHad);
        }
        if d.base_version != self.version {
            return Err(FusionError::Gap {
                have: self.version,
                base: d.base_version,
            });
        }
        self.check_delta(d, "delta")?;
        self.write_delta(d);
        self.version = d.version;
        Ok(Applied::Applied)
    }

    /// A follower's step: [`Self::apply_delta`], plus what to do about a gap or a leader's
    /// [announcement](GraphDelta::announcement) of its version after a restart.
    pub fn follow(&mut self, d: &GraphDelta) -> Result<Followed, FusionError> {
        if d.is_announcement() {
            return Ok(if d.version == self.version {
                Followed::AlreadyHad
            } else {
                Followed::Resync {
                    leader_behind: d.version < self.version,
                }
            });
        }
        match self.apply_delta(d) {
            Ok(Applied::Applied) => Ok(Followed::Applied),
            Ok(Applied::AlreadyHad) => Ok(Followed::AlreadyHad),
            Err(FusionError::Gap { .. }) => Ok(Followed::Resync {
                leader_behind: false,
            }),
            Err(e) => Err(e),
        }
    }

    /// The whole graph at its current version.
    pub fn snapshot(&self) -> GraphSnapshot {
        GraphSnapshot {
            version: self.version,
            instances: self.instances().collect(),
            relations: self.relations().collect(),
        }
    }

    /// Instances whose floor-plane (x, z) distance to `p` is at most `radius_m`, by id. The
    /// world frame is AI2-THOR's (y up): waypoints are floor points and the 360-degree camera
    /// sees all heights, so height does not count.
    pub fn instances_near<'a>(
        &'a self,
        p: &'a Point3<f64>,
        radius_m: f64,
    ) -> impl Iterator<Item = Instance> + 'a {
        self.ids_near(p, radius_m)
            .into_iter()
            .filter_map(|id| Some(self.instances.wire(id, self.instances.get(id)?)))
    }

    /// The distinct labels of [`Self::instances_near`], sorted: the evidence at a waypoint.
    /// Its cost is the instances near `p`, not the graph's size.
    pub fn labels_near(&self, p: &Point3<f64>, radius_m: f64) -> Vec<String> {
        let mut seen = vec![false; self.instances.labels.len()];
        self.for_each_near(p, radius_m, |s| seen[s.label as usize] = true);
        let labels = (0..seen.len() as u32).filter(|&l| seen[l as usize]);
        self.label_names(labels)
            .into_iter()
            .map(str::to_owned)
            .collect()
    }

    /// Every distinct label (all instances), sorted. Its cost is the labels, not the
    /// instances: the graph counts them as they come and go.
    pub fn labels(&self) -> Vec<String> {
        self.label_strs().into_iter().map(str::to_owned).collect()
    }

    /// [`Self::labels`], borrowed.
    pub fn label_strs(&self) -> Vec<&str> {
        self.label_names(self.instances.label_ids())
    }

    /// Distinct interned labels as their names, sorted by text.
    fn label_names(&self, labels: impl Iterator<Item = u32>) -> Vec<&str> {
        let names = &self.instances.labels;
        let mut ids: Vec<u32> = labels.collect();
        ids.sort_unstable_by(|&a, &b| names.cmp(a, b));
        ids.into_iter().map(|l| names.name(l)).collect()
    }

    /// The distinct (subject label, predicate, object label) triplets of the graph's relations,
    /// sorted: the edges of the Markov network. Its cost is the triplets, not the relations:
    /// the graph counts them as they come and go.
    pub fn triplets(&self) -> Vec<(String, String, String)> {
        self.triplet_strs()
            .into_iter()
            .map(|(s, p, o)| (s.to_owned(), p.to_owned(), o.to_owned()))
            .collect()
    }

    /// [`Self::triplets`], borrowed.
    pub fn triplet_strs(&self) -> Vec<(&str, &str, &str)> {
        let (names, predicates) = (&self.instances.labels, &self.instances.predicates);
        // By the names' ranks: the names' order, for integer comparisons.
        let (label_rank, predicate_rank) = (names.ranks(), predicates.ranks());
        // One integer key per triplet: ranks are below 2^21 (the names are interned u32s
        // of a vocabulary; a graph with more than two million labels sorts by the tuple).
        let wide = label_rank.len().max(predicate_rank.len()) >= 1 << 21;
        let key = |&(s, p, o): &(u32, u32, u32)| -> (u64, u64) {
            let (s, p, o) = (
                u64::from(label_rank[s as usize]),
                u64::from(predicate_rank[p as usize]),
                u64::from(label_rank[o as usize]),
            );
            if wide {
                (s, (p << 32) | o)
            } else {
                ((s << 42) | (p << 21) | o, 0)
            }
        };
        let mut keyed: Vec<((u64, u64), LabelTriplet)> =
            self.instances.triplet_ids().map(|t| (key(&t), t)).collect();
        keyed.sort_unstable_by_key(|(k, _)| *k);
        keyed
            .into_iter()
            .map(|(_, (s, p, o))| (names.name(s), predicates.name(p), names.name(o)))
            .collect()
    }

    /// Changes with [`Self::labels`] and [`Self::triplets`]: equal stamps of one graph mean
    /// equal answers, so a reader may keep what it built from them (the context model's
    /// network).
    pub fn structure_stamp(&self) -> Stamp {
        self.edits.stamp(self.instances.structure_edits())
    }

    /// Changes whenever an instance within `radius_m` of `p` on the floor may have changed
    /// (came, went, moved, was relabelled): equal stamps of one graph mean equal
    /// [`Self::labels_near`] and [`Self::instances_near`] positions and labels, so a reader
    /// may keep them. Its cost is the columns the radius overlaps.
    pub fn stamp_near(&self, p: &Point3<f64>, radius_m: f64) -> Stamp {
        let (lo, hi) = self.columns_within(p, radius_m);
        let span = |a: i64, b: i64| (i128::from(b) - i128::from(a) + 1).max(0);
        let probes = span(lo[0], hi[0]) * span(lo[1], hi[1]);
        // Columns keep their entries once edited: when the radius spans more than there are,
        // the latest edit anywhere.
        let edits = if probes > self.columns.len() as i128 {
            self.edits.count()
        } else {
            let mut latest = 0;
            for x in lo[0]..=hi[0] {
                for z in lo[1]..=hi[1] {
                    if let Some(list) = self.columns.get(&[x, z]) {
                        latest = latest.max(list.edited);
                    }
                }
            }
            latest
        };
        self.edits.stamp(edits)
    }
}

/// `v.floor() as i64` without the call to libm that baseline x86-64 makes of `floor` (a
/// column is computed several times per detection).
fn floor(v: f64) -> i64 {
    let t = v as i64;
    if (t as f64) > v {
        t.saturating_sub(1)
    } else {
        t
    }
}

/// Floor-plane (x, z) distance at most `radius_m`, as `hypot(dx, dz) <= radius_m` decides it;
/// `hypot` (libm's, careful and slow) only for the points near the circle's edge.
fn near(a: &Point3<f64>, b: &Point3<f64>, radius_m: f64) -> bool {
    near_floor(a.x, a.z, b, radius_m)
}

/// [`near`] for a point given by its floor coordinates.
fn near_floor(x: f64, z: f64, b: &Point3<f64>, radius_m: f64) -> bool {
    let (dx, dz) = ((x - b.x).abs(), (z - b.z).abs());
    if dx > radius_m || dz > radius_m {
        // hypot(dx, dz) >= max(dx, dz) > radius_m.
        return false;
    }
    if dx + dz <= radius_m * (1.0 - 1e-12) {
        // hypot(dx, dz) <= dx + dz, with room for rounding.
        return true;
    }
    if radius_m < 1e150 {
        // The squares decide unless they stand within a hair of each other: their rounding
        // errors are some 1e-16, so outside a band of 1e-9 they agree with `hypot`, which
        // costs ten times more.
        let (d2, r2) = (dx * dx + dz * dz, radius_m * radius_m);
        if d2 <= r2 * (1.0 - 1e-9) {
            return true;
        }
        if d2 >= r2 * (1.0 + 1e-9) {
            return false;
        }
    }
    dx.hypot(dz) <= radius_m
}

#[cfg(test)]
mod tests {
    #[test]
    fn floor_is_f64_floor() {
        for v in [
            0.0, -0.0, 0.5, -0.5, 1.0, -1.0, 2.999, -2.999, 1e15, -1e15, 4.5e18, -9.3e18, 1e300,
            -1e300,
        ] {
            assert_eq!(super::floor(v), v.floor() as i64, "{v}");
        }
        assert_eq!(super::floor(f64::NAN), 0);
        assert_eq!(super::floor(f64::INFINITY), i64::MAX);
        assert_eq!(super::floor(f64::NEG_INFINITY), i64::MIN);
    }
}
