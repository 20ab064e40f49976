//! The tables behind [`GlobalGraph`](crate::GlobalGraph): instances, the index entries and the
//! relations, laid out for the lookups a fused detection makes.
//!
//! On a graph of 100,000 instances every lookup is a cache miss, so the layout counts them: a
//! hash map by id (one or two misses, where a B-tree of 100,000 ids costs about five), labels,
//! robots and predicates interned (no string on the heap to chase, compare or copy per
//! detection), index entries held inline, and an instance's relations kept in its own slot (an
//! image's relations join instances the image just matched, whose slots are in cache). The
//! wire's [`Instance`] and [`InstanceRelation`] are built from these when the graph hands them
//! out (deltas, snapshots, readers).

use nalgebra::Point3;
use sarp_wire::{Instance, InstanceRelation};
use smallvec::SmallVec;
use std::cmp::Ordering;
use std::collections::{BTreeSet, HashMap};

/// Hash maps keyed by ids, names and floor columns: foldhash, not SipHash, since a probe should
/// cost a cache miss and no more. Its seed is fixed, so the graph is the same process to
/// process in its timing as in its results (which never depend on a map's order: readers sort).
/// The keys come from the fleet's own detector and poses, not from strangers.
pub(crate) type FastMap<K, V> = HashMap<K, V, foldhash::fast::FixedState>;

/// A relation by (subject, interned predicate, object).
pub(crate) type RelKey = (u64, u32, u64);

/// A relation by (subject's label, predicate, object's label), all interned: an edge of the
/// context model's Markov network.
pub(crate) type LabelTriplet = (u32, u32, u32);

/// Strings interned as dense ids: the graph's labels, robots and predicates, a vocabulary of
/// tens to hundreds that is never forgotten.
#[derive(Debug, Clone, Default)]
pub(crate) struct Names {
    names: Vec<String>,
    ids: FastMap<String, u32>,
}

impl Names {
    pub(crate) fn intern(&mut self, name: &str) -> u32 {
        if let Some(&id) = self.ids.get(name) {
            return id;
        }
        let id = self.names.len() as u32;
        self.names.push(name.to_owned());
        self.ids.insert(name.to_owned(), id);
        id
    }

    pub(crate) fn len(&self) -> usize {
        self.names.len()
    }

    pub(crate) fn name(&self, id: u32) -> &str {
        &self.names[id as usize]
    }

    /// Each id's place among the names sorted by text: comparing ranks is comparing names.
    pub(crate) fn ranks(&self) -> Vec<u32> {
        let mut ids: Vec<u32> = (0..self.names.len() as u32).collect();
        ids.sort_unstable_by(|&a, &b| self.name(a).cmp(self.name(b)));
        let mut rank = vec![0; ids.len()];
        for (r, id) in ids.into_iter().enumerate() {
            rank[id as usize] = r as u32;
        }
        rank
    }

    /// By the names' text, not the ids' order of interning.
    pub(crate) fn cmp(&self, a: u32, b: u32) -> Ordering {
        if a == b {
            Ordering::Equal
        } else {
            self.name(a).cmp(self.name(b))
        }
    }
}

/// An instance as the graph keeps it: [`Instance`] with its label and robots interned, and
/// the relations it takes part in.
#[derive(Debug, Clone)]
pub(crate) struct Slot {
    pub(crate) label: u32,
    pub(crate) position: Point3<f64>,
    pub(crate) observations: u32,
    /// Robots, sorted by name.
    pub(crate) seen_by: SmallVec<[u32; 3]>,
    links: Links,
}

impl Slot {
    pub(crate) fn new(
        label: u32,
        position: Point3<f64>,
        observations: u32,
        seen_by: SmallVec<[u32; 3]>,
    ) -> Self {
        Self {
            label,
            position,
            observations,
            seen_by,
            links: Links::default(),
        }
    }
}

/// An instance's relations: those it is the subject of, with their counts, and those it is the
/// object of (named by subject and predicate, so removing it reaches the subjects' lists).
#[derive(Debug, Clone, Default)]
struct Links {
    /// (predicate, object, observations).
    out: SmallVec<[(u32, u64, u32); 1]>,
    /// (subject, predicate).
    inc: SmallVec<[(u64, u32); 1]>,
}

/// The instances by id, and the ids in order for the readers that go by ascending id.
///
/// It also counts the instances of each label and the relations of each label triplet as they
/// come and go, so that the graph's distinct labels and triplets (the context model's
/// network) cost their own number to read, not the graph's size, and so that a reader can
/// tell from [`Self::structure_edits`] whether that network changed.
#[derive(Debug, Clone, Default)]
pub(crate) struct Instances {
    by_id: FastMap<u64, Slot>,
    order: BTreeSet<u64>,
    pub(crate) labels: Names,
    pub(crate) robots: Names,
    pub(crate) predicates: Names,
    relations: usize,
    /// Instances per interned label.
    label_counts: Vec<u32>,
    /// Relations per label triplet; a triplet is removed when its count falls to 0.
    triplet_counts: FastMap<LabelTriplet, u32>,
    /// How many times a label or a triplet appeared or disappeared.
    structure_edits: u64,
}

impl Instances {
    pub(crate) fn len(&self) -> usize {
        self.by_id.len()
    }

    pub(crate) fn get(&self, id: u64) -> Option<&Slot> {
        self.by_id.get(&id)
    }

    pub(crate) fn contains(&self, id: u64) -> bool {
        self.by_id.contains_key(&id)
    }

    /// Stores an instance's state; one already there keeps its relations.
    pub(crate) fn insert(&mut self, id: u64, mut slot: Slot) {
        let label = slot.label;
        match self.by_id.get(&id).map(|old| old.label) {
            Some(old_label) if old_label != label => {
                // Relabelled (a leader's delta): its relations change triplet.
                self.count_links(id, -1);
                self.count_label(old_label, -1);
                if let Some(old) = self.by_id.get_mut(&id) {
                    slot.links = std::mem::take(&mut old.links);
                    *old = slot;
                }
                self.count_label(label, 1);
                self.count_links(id, 1);
            }
            Some(_) => {
                if let Some(old) = self.by_id.get_mut(&id) {
                    slot.links = std::mem::take(&mut old.links);
                    *old = slot;
                }
            }
            None => {
                self.by_id.insert(id, slot);
                self.order.insert(id);
                self.count_label(label, 1);
            }
        }
    }

    /// Adds `by` (1 or -1) to the instances of `label`.
    fn count_label(&mut self, label: u32, by: i32) {
        let i = label as usize;
        if self.label_counts.len() <= i {
            self.label_counts.resize(i + 1, 0);
        }
        let n = &mut self.label_counts[i];
        let was = *n;
        *n = n.saturating_add_signed(by);
        if (was == 0) != (*n == 0) {
            self.structure_edits += 1;
        }
    }

    /// Adds `by` (1 or -1) to the relations of `triplet`.
    fn count_triplet(&mut self, triplet: LabelTriplet, by: i32) {
        let n = self.triplet_counts.entry(triplet).or_insert(0);
        let was = *n;
        *n = n.saturating_add_signed(by);
        if *n == 0 {
            self.triplet_counts.remove(&triplet);
        }
        if (was > 0) != self.triplet_counts.contains_key(&triplet) {
            self.structure_edits += 1;
        }
    }

    /// Adds `by` (1 or -1) to the triplet of every relation `id` takes part in.
    fn count_links(&mut self, id: u64, by: i32) {
        let Some(slot) = self.by_id.get(&id) else {
            return;
        };
        let label_of = |other: u64| {
            if other == id {
                Some(slot.label)
            } else {
                self.by_id.get(&other).map(|o| o.label)
            }
        };
        let triplets: Vec<LabelTriplet> = slot
            .links
            .out
            .iter()
            .filter_map(|&(p, o, _)| Some((slot.label, p, label_of(o)?)))
            .chain(
                slot.links
                    .inc
                    .iter()
                    .filter_map(|&(s, p)| Some((label_of(s)?, p, slot.label))),
            )
            .collect();
        for t in triplets {
            self.count_triplet(t, by);
        }
    }

    /// How many times a label or a label triplet appeared in the graph or left it: equal
    /// counts mean the same [`Self::label_ids`] and [`Self::triplet_ids`].
    pub(crate) fn structure_edits(&self) -> u64 {
        self.structure_edits
    }

    /// The labels of at least one instance.
    pub(crate) fn label_ids(&self) -> impl Iterator<Item = u32> + '_ {
        (0..self.label_counts.len() as u32).filter(|&l| self.label_counts[l as usize] > 0)
    }

    /// The label triplets of at least one relation, in no particular order.
    pub(crate) fn triplet_ids(&self) -> impl Iterator<Item = LabelTriplet> + '_ {
        self.triplet_counts.keys().copied()
    }

    /// Removes an instance and every relation it takes part in.
    pub(crate) fn remove(&mut self, id: u64) -> Option<Slot> {
        self.count_links(id, -1);
        let old = self.by_id.remove(&id)?;
        self.count_label(old.label, -1);
        self.order.remove(&id);
        for &(p, o, _) in &old.links.out {
            if o != id {
                if let Some(object) = self.by_id.get_mut(&o) {
                    object.links.inc.retain(|x| *x != (id, p));
                }
            }
        }
        for &(s, p) in &old.links.inc {
            if let Some(subject) = self.by_id.get_mut(&s) {
                subject.links.out.retain(|x| (x.0, x.1) != (p, id));
            }
        }
        self.relations -= old.links.out.len() + old.links.inc.len();
        Some(old)
    }

    /// Relations in the graph.
    pub(crate) fn relation_count(&self) -> usize {
        self.relations
    }

    /// One more observation of relation `k` (a new one starts at 1); returns the new count,
    /// or `None` if its subject or object is not in the graph.
    pub(crate) fn count_relation(&mut self, k: RelKey) -> Option<u32> {
        let (s, p, o) = k;
        if !self.by_id.contains_key(&o) {
            return None;
        }
        let subject = self.by_id.get_mut(&s)?;
        if let Some(r) = subject.links.out.iter_mut().find(|r| (r.0, r.1) == (p, o)) {
            r.2 = r.2.saturating_add(1);
            return Some(r.2);
        }
        self.link(k, 1);
        Some(1)
    }

    /// Sets relation `k`'s count (a leader's delta or snapshot); ignored if its subject or
    /// object is not in the graph (a checked delta names only instances it has).
    pub(crate) fn set_relation(&mut self, k: RelKey, observations: u32) {
        let (s, p, o) = k;
        if !self.by_id.contains_key(&o) {
            return;
        }
        let Some(subject) = self.by_id.get_mut(&s) else {
            return;
        };
        if let Some(r) = subject.links.out.iter_mut().find(|r| (r.0, r.1) == (p, o)) {
            r.2 = observations;
            return;
        }
        self.link(k, observations);
    }

    /// Adds a new relation; its subject and object are in the graph.
    fn link(&mut self, (s, p, o): RelKey, observations: u32) {
        let labels = self.by_id.get(&s).zip(self.by_id.get(&o));
        if let Some((subject, object)) = labels {
            let t = (subject.label, p, object.label);
            self.count_triplet(t, 1);
        }
        if let Some(subject) = self.by_id.get_mut(&s) {
            subject.links.out.push((p, o, observations));
            self.relations += 1;
        }
        if o != s {
            if let Some(object) = self.by_id.get_mut(&o) {
                object.links.inc.push((s, p));
            }
        }
    }

    /// Every relation with its count, in no particular order.
    pub(crate) fn relations_unordered(&self) -> impl Iterator<Item = (RelKey, u32)> + '_ {
        self.by_id
            .iter()
            .flat_map(|(&s, slot)| slot.links.out.iter().map(move |&(p, o, n)| ((s, p, o), n)))
    }

    /// Every relation with its count, by [`Self::cmp_relations`].
    pub(crate) fn relations_sorted(&self) -> Vec<(RelKey, u32)> {
        let mut all: Vec<(RelKey, u32)> = self.relations_unordered().collect();
        all.sort_unstable_by(|a, b| self.cmp_relations(&a.0, &b.0));
        all
    }

    /// By (subject, predicate's text, object).
    pub(crate) fn cmp_relations(&self, a: &RelKey, b: &RelKey) -> Ordering {
        a.0.cmp(&b.0)
            .then_with(|| self.predicates.cmp(a.1, b.1))
            .then(a.2.cmp(&b.2))
    }

    pub(crate) fn wire_relation(&self, k: RelKey, observations: u32) -> InstanceRelation {
        InstanceRelation {
            subject: k.0,
            predicate: self.predicates.name(k.1).to_owned(),
            object: k.2,
            observations,
        }
    }

    /// (id, slot) by ascending id.
    pub(crate) fn iter(&self) -> impl Iterator<Item = (u64, &Slot)> + '_ {
        self.order
            .iter()
            .filter_map(|&id| Some((id, self.by_id.get(&id)?)))
    }

    /// A re-sighting of `id` by `robot` at `w`: the running mean moves and the robot joins
    /// `seen_by`. Returns (position before, observations after).
    pub(crate) fn resight(
        &mut self,
        id: u64,
        w: &Point3<f64>,
        robot: u32,
    ) -> Option<(Point3<f64>, u32)> {
        let slot = self.by_id.get_mut(&id)?;
        let from = slot.position;
        slot.observations = slot.observations.saturating_add(1);
        slot.position += (w - slot.position) / f64::from(slot.observations);
        let robots = &self.robots;
        if let Err(pos) = slot.seen_by.binary_search_by(|r| robots.cmp(*r, robot)) {
            slot.seen_by.insert(pos, robot);
        }
        Some((from, slot.observations))
    }

    /// The wire's instance for a slot.
    pub(crate) fn wire(&self, id: u64, slot: &Slot) -> Instance {
        Instance {
            id,
            label: self.labels.name(slot.label).to_owned(),
            position: slot.position,
            observations: slot.observations,
            seen_by: slot
                .seen_by
                .iter()
                .map(|&r| self.robots.name(r).to_owned())
                .collect(),
        }
    }

    /// A slot for the wire's instance (a leader's delta or snapshot), interning its names;
    /// `seen_by` keeps the leader's order.
    pub(crate) fn slot(&mut self, inst: &Instance) -> Slot {
        Slot::new(
            self.labels.intern(&inst.label),
            inst.position,
            inst.observations,
            inst.seen_by.iter().map(|r| self.robots.intern(r)).collect(),
        )
    }
}

/// The ids in one index entry, ascending: mostly one or two, held in the entry itself (no
/// allocation, no second cache miss); a tree would cost both.
#[derive(Debug, Clone, Default)]
pub(crate) struct IdList(SmallVec<[u64; 2]>);

impl IdList {
    pub(crate) fn insert(&mut self, id: u64) {
        if let Err(pos) = self.0.binary_search(&id) {
            self.0.insert(pos, id);
        }
    }

    pub(crate) fn remove(&mut self, id: u64) {
        if let Ok(pos) = self.0.binary_search(&id) {
            self.0.remove(pos);
        }
    }

    pub(crate) fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    pub(crate) fn iter(&self) -> std::slice::Iter<'_, u64> {
        self.0.iter()
    }
}

/// An instance as its floor column lists it: its label and floor position beside its id, so
/// that "what stands near this point" reads the column's memory and not every instance's
/// slot (on a large graph each slot is a cache miss).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Standing {
    pub(crate) id: u64,
    pub(crate) label: u32,
    pub(crate) x: f64,
    pub(crate) z: f64,
}

impl Standing {
    pub(crate) fn new(id: u64, label: u32, position: &Point3<f64>) -> Self {
        Self {
            id,
            label,
            x: position.x,
            z: position.z,
        }
    }
}

/// The instances standing in one floor column, by ascending id, and when the column last
/// changed (the graph's edit count: `crate::stamp`). A column that empties keeps its entry, so
/// that its last edit still tells a reader it changed.
#[derive(Debug, Clone, Default)]
pub(crate) struct ColumnList {
    standing: Vec<Standing>,
    pub(crate) edited: u64,
}

impl ColumnList {
    /// Adds an instance, or updates the one of its id.
    pub(crate) fn put(&mut self, standing: Standing) {
        match self.standing.binary_search_by_key(&standing.id, |s| s.id) {
            Ok(pos) => self.standing[pos] = standing,
            Err(pos) => self.standing.insert(pos, standing),
        }
    }

    pub(crate) fn remove(&mut self, id: u64) {
        if let Ok(pos) = self.standing.binary_search_by_key(&id, |s| s.id) {
            self.standing.remove(pos);
        }
    }

    pub(crate) fn iter(&self) -> std::slice::Iter<'_, Standing> {
        self.standing.iter()
    }
}
