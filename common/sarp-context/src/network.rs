//! The pairwise binary Markov network `N` built from the global scene graph (Algorithm 1 lines
//! 3 and 7-10).
//!
//! Nodes: `Q` (node 0, the target class), its duplicate `Q'` (node 1, joined to `Q` by a
//! co-occurrence edge, so the network is never empty and `Q` carries its dataset prior even
//! before anything is seen), then one binary node per label of the global graph ("label present
//! at the location"). A label equal to the target's is the `Q` node itself, not a new node.
//!
//! Edges, each with a CALC phi potential: `Q - v` (co-occurrence) for every label `v`, and one
//! per observed relation `(v, predicate, v')`, keyed by direction and predicate, so "Apple on
//! Table" and "Table on Apple" are two edges. Relations of a label with itself are skipped (a
//! pairwise network has no self-loops).
//!
//! **Topology** ([`Topology`]). The above is [`Topology::Star`]. [`Topology::Paper`], the
//! default, is Algorithm 1's network (lines 3 and 7): the same nodes, but the only
//! edges are `Q - Q'` and the local graphs' relations, so a label is tied to `Q` only through
//! relations the target took part in ("Banana on DiningTable"), or through a chain of relations.
//!
//! **Potentials** ([`Potentials`]). With [`Potentials::Joint`] and
//! [`Potentials::Literal`] every edge keeps the CALC phi table it got when added, loops and
//! parallel edges included, and BP runs on the whole network. With
//! [`Potentials::Conditional`] (the default) the network is read as a Bayesian network rooted at `Q`: a
//! breadth-first spanning forest from `Q` (edges in insertion order, then the remaining
//! components from their lowest node) orients each tree edge from the node nearer `Q` (the
//! target's side on `Q`'s own edges) to the other, whose potential becomes
//! `P(child | parent)`, and `Q - Q'` carries `Q`'s prior once. Edges that would close a loop
//! or duplicate a tied pair (e.g. "Apple on Table" after "Apple near Table"), and edges into a
//! label `D` has never seen (whose pseudo-counts alone would claim a likelihood ratio of about
//! `1 / P(Q)`), are inactive: they stay in [`MarkovNetwork::edges`] for inspection but are left
//! out of the factor graph. That is what makes every free label exactly neutral (summing a
//! leaf's conditional gives 1) and BP exact (a forest); the "read from the target's or the
//! subject's side" of `docs/design.md` §5 is this rule wherever the relations form a tree
//! hanging from `Q` with subjects nearer `Q`. The orientation is recomputed from the stored
//! counts after each local graph, without new dataset queries.
//!
//! The network grows incrementally, as the paper's implementation does: adding a local scene
//! graph computes potentials only for the nodes and edges that are new; existing edges keep the
//! potential they were given.

use crate::{FastMap, FastSet};
use std::cmp::Ordering;
use std::collections::VecDeque;

use crate::calc_phi::{CalcPhi, EdgeCounts, PairPotential, Potentials, Relation};
use crate::dataset::{CooccurrenceCounts, Triplet};
use crate::factor_graph::{FactorError, FactorGraph};

/// Node index of the target `Q`.
pub const Q_NODE: usize = 0;
/// Node index of the duplicate `Q'`.
pub const Q_PRIME_NODE: usize = 1;

/// Which edges the Markov network has (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Topology {
    /// Algorithm 1's network (the default): `Q - Q'` and the local graphs' relations only.
    #[default]
    Paper,
    /// A `Q - v` co-occurrence edge for every label, plus the relations. With joint potentials
    /// it is the ablation behind the original Table I; with conditional potentials and no
    /// relations it is the naive-Bayes context prior.
    Star,
}

impl Topology {
    pub const ALL: [Topology; 2] = [Topology::Paper, Topology::Star];

    /// The CLI spelling (`--network paper|star`).
    pub fn as_str(self) -> &'static str {
        match self {
            Topology::Paper => "paper",
            Topology::Star => "star",
        }
    }
}

impl std::fmt::Display for Topology {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for Topology {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Topology::ALL
            .into_iter()
            .find(|t| t.as_str() == s)
            .ok_or_else(|| format!("unknown network {s:?}; expected paper or star"))
    }
}

/// One edge and its potential `phi[x_a][x_b]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Edge {
    pub a: usize,
    pub b: usize,
    pub relation: Relation,
    /// The potential in the factor graph (for conditional potentials: `P(child | parent)`,
    /// times `Q`'s prior on `Q - Q'`).
    pub phi: PairPotential,
    /// The counts behind `phi`, as the network's [`Potentials`] read them.
    pub counts: EdgeCounts,
    /// Whether the edge is in the factor graph (always, except for conditional potentials:
    /// module docs).
    pub active: bool,
}

#[derive(Debug, Clone, PartialEq)]
pub struct MarkovNetwork {
    target: String,
    calc: CalcPhi,
    topology: Topology,
    potentials: Potentials,
    /// Node names; `names[0]` is the target, `names[1]` is `"<target>'"`.
    names: Vec<String>,
    index: FastMap<String, usize>,
    /// `#images containing the node's label` (conditional potentials only, else empty).
    label_counts: Vec<u64>,
    edges: Vec<Edge>,
    edge_keys: FastSet<(usize, Relation, usize)>,
}

impl MarkovNetwork {
    /// The initial network `{Q, Q'}` with the `Q - Q'` edge, in the star topology with joint
    /// potentials ([`MarkovNetwork::with_options`] takes others).
    pub fn new(target: &str, data: &(impl CooccurrenceCounts + ?Sized), calc: CalcPhi) -> Self {
        Self::with_options(target, data, calc, Topology::Star, Potentials::Joint)
    }

    /// The initial network `{Q, Q'}` with the given topology and potentials.
    pub fn with_options(
        target: &str,
        data: &(impl CooccurrenceCounts + ?Sized),
        calc: CalcPhi,
        topology: Topology,
        potentials: Potentials,
    ) -> Self {
        let counts = CalcPhi::counts_for(potentials, data, target, &Relation::CoOccurrence, target);
        let mut index = FastMap::default();
        index.insert(target.to_owned(), Q_NODE);
        let mut net = Self {
            target: target.to_owned(),
            calc,
            topology,
            potentials,
            names: vec![target.to_owned(), format!("{target}'")],
            index,
            label_counts: Vec::new(),
            edges: Vec::new(),
            edge_keys: FastSet::default(),
        };
        if potentials == Potentials::Conditional {
            let n = data.label_count(target);
            net.label_counts = vec![n, n];
        }
        net.edge_keys
            .insert((Q_NODE, Relation::CoOccurrence, Q_PRIME_NODE));
        net.push_edge(Q_NODE, Q_PRIME_NODE, Relation::CoOccurrence, counts);
        net.orient();
        net
    }

    pub fn target(&self) -> &str {
        &self.target
    }

    pub fn topology(&self) -> Topology {
        self.topology
    }

    pub fn potentials(&self) -> Potentials {
        self.potentials
    }

    /// Node of a label (`Q_NODE` for the target's label).
    pub fn node(&self, label: &str) -> Option<usize> {
        self.index.get(label).copied()
    }

    /// The nodes a location's labels clamp: each label's node once, in node order, the
    /// target's own label left out (it is the query, not evidence).
    pub fn evidence_nodes(&self, labels: &[String]) -> Vec<usize> {
        let mut nodes: Vec<usize> = labels
            .iter()
            .filter_map(|l| self.node(l))
            .filter(|&n| n != Q_NODE)
            .collect();
        nodes.sort_unstable();
        nodes.dedup();
        nodes
    }

    pub fn node_names(&self) -> &[String] {
        &self.names
    }

    pub fn node_count(&self) -> usize {
        self.names.len()
    }

    pub fn edges(&self) -> &[Edge] {
        &self.edges
    }

    fn push_edge(&mut self, a: usize, b: usize, relation: Relation, counts: EdgeCounts) {
        // Joint and literal potentials are fixed when the edge is added;
        // conditional ones are set by `orient`.
        let phi = self.calc.normalise(&counts);
        self.edges.push(Edge {
            a,
            b,
            relation,
            phi,
            counts,
            active: true,
        });
    }

    fn ensure_node(&mut self, label: &str, data: &(impl CooccurrenceCounts + ?Sized)) -> usize {
        if let Some(&n) = self.index.get(label) {
            return n;
        }
        let n = self.names.len();
        self.names.push(label.to_owned());
        self.index.insert(label.to_owned(), n);
        if self.potentials == Potentials::Conditional {
            self.label_counts.push(data.label_count(label));
        }
        if self.topology == Topology::Star {
            let counts = CalcPhi::counts_for(
                self.potentials,
                data,
                &self.target,
                &Relation::CoOccurrence,
                label,
            );
            self.edge_keys.insert((Q_NODE, Relation::CoOccurrence, n));
            self.push_edge(Q_NODE, n, Relation::CoOccurrence, counts);
        }
        n
    }

    /// Adds one local scene graph's labels and relations; returns how many edges were new.
    /// Only new nodes and edges query `data`.
    pub fn add_local_graph(
        &mut self,
        labels: &[String],
        triplets: &[Triplet],
        data: &(impl CooccurrenceCounts + ?Sized),
    ) -> usize {
        self.add_graph(labels, triplets, data)
    }

    /// [`Self::add_local_graph`] on borrowed or owned names.
    pub(crate) fn add_graph<L: AsRef<str>, T: AsRef<str>>(
        &mut self,
        labels: &[L],
        triplets: &[(T, T, T)],
        data: &(impl CooccurrenceCounts + ?Sized),
    ) -> usize {
        let before = self.edges.len();
        for l in labels {
            self.ensure_node(l.as_ref(), data);
        }
        for (s, p, o) in triplets {
            self.add_relation((s.as_ref(), p.as_ref(), o.as_ref()), data);
        }
        self.orient();
        self.edges.len() - before
    }

    /// Appends the edge of one relation unless it is a self-loop or already there.
    fn add_relation(
        &mut self,
        (s, p, o): (&str, &str, &str),
        data: &(impl CooccurrenceCounts + ?Sized),
    ) {
        let a = self.ensure_node(s, data);
        let b = self.ensure_node(o, data);
        if a == b {
            return;
        }
        let rel = Relation::Predicate(p.to_owned());
        if self.edge_keys.contains(&(a, rel.clone(), b)) {
            return;
        }
        let counts = CalcPhi::counts_for(self.potentials, data, s, &rel, o);
        self.edge_keys.insert((a, rel.clone(), b));
        self.push_edge(a, b, rel, counts);
    }

    /// Makes this network the one a new network given `labels` and then `triplets` in one
    /// [`Self::add_local_graph`] builds, when this one was built so from the same labels and
    /// other triplets (both sorted and distinct, as `context_network` hands them over): the
    /// relations that stayed keep their edges and counts, those gone lose theirs, new ones
    /// query `data`, and the orientation is recomputed. Equal, field for field, to the
    /// network built afresh (tests), at the cost of the change and one pass over the edges.
    pub fn replace_relations<T: AsRef<str>>(
        &mut self,
        triplets: &[(T, T, T)],
        data: &(impl CooccurrenceCounts + ?Sized),
    ) {
        // Relation edges follow the co-occurrence ones, in the order of their triplets.
        let first = self
            .edges
            .iter()
            .position(|e| matches!(e.relation, Relation::Predicate(_)))
            .unwrap_or(self.edges.len());
        let old = self.edges.split_off(first);
        let mut kept = old.into_iter().peekable();
        for (s, p, o) in triplets {
            let t = (s.as_ref(), p.as_ref(), o.as_ref());
            loop {
                let order = kept.peek().map(|e| self.edge_triplet(e).cmp(&t));
                match order {
                    // An edge of a relation no longer there goes, with its key.
                    Some(Ordering::Less) => {
                        let gone = kept.next().expect("peeked");
                        self.edge_keys.remove(&(gone.a, gone.relation, gone.b));
                    }
                    Some(Ordering::Equal) => {
                        let e = kept.next().expect("peeked");
                        self.edges.push(e);
                        break;
                    }
                    Some(Ordering::Greater) | None => {
                        self.add_relation(t, data);
                        break;
                    }
                }
            }
        }
        for gone in kept {
            self.edge_keys.remove(&(gone.a, gone.relation, gone.b));
        }
        self.orient();
    }

    /// The (subject, predicate, object) of a relation edge.
    fn edge_triplet<'a>(&'a self, e: &'a Edge) -> (&'a str, &'a str, &'a str) {
        let p = match &e.relation {
            Relation::Predicate(p) => p.as_str(),
            Relation::CoOccurrence => "",
        };
        (self.names[e.a].as_str(), p, self.names[e.b].as_str())
    }

    /// Conditional potentials: the spanning forest from `Q` and each tree edge's
    /// `P(child | parent)` (module docs). A no-op for joint and literal potentials.
    fn orient(&mut self) {
        if self.potentials != Potentials::Conditional {
            return;
        }
        let n = self.names.len();
        let mut adj: Vec<Vec<usize>> = vec![Vec::new(); n];
        for (i, e) in self.edges.iter().enumerate() {
            adj[e.a].push(i);
            adj[e.b].push(i);
        }
        let mut visited = vec![false; n];
        let mut active = vec![false; self.edges.len()];
        let mut parent_is_a = vec![true; self.edges.len()];
        let mut queue = VecDeque::new();
        for root in std::iter::once(Q_NODE).chain(0..n) {
            if visited[root] {
                continue;
            }
            visited[root] = true;
            queue.push_back(root);
            while let Some(u) = queue.pop_front() {
                for &i in &adj[u] {
                    let e = &self.edges[i];
                    let w = if e.a == u { e.b } else { e.a };
                    // A label D never saw carries no information; its pseudo-counts alone
                    // would (module docs). Q' is Q's duplicate, always tied.
                    if visited[w] || (w != Q_PRIME_NODE && self.label_counts[w] == 0) {
                        continue;
                    }
                    visited[w] = true;
                    active[i] = true;
                    parent_is_a[i] = e.a == u;
                    queue.push_back(w);
                }
            }
        }
        let prior = {
            let c = &self.edges[0].counts;
            // Q - Q' counts: [[N - #Q, 0], [0, #Q]].
            self.calc
                .prior(c.counts[1][1], c.counts[0][0] + c.counts[1][1])
        };
        for (i, e) in self.edges.iter_mut().enumerate() {
            e.active = active[i];
            e.phi = if active[i] {
                self.calc.conditional(&e.counts, parent_is_a[i])
            } else {
                [[1.0; 2]; 2]
            };
        }
        // Edge 0 is Q - Q', always active with Q as parent: Q's prior, once.
        for (x, row) in self.edges[0].phi.iter_mut().enumerate() {
            row.iter_mut().for_each(|p| *p *= prior[x]);
        }
    }

    /// The network as a factor graph: variable i is node i (binary), one factor per active
    /// edge (every edge but those conditional potentials leave out).
    pub fn to_factor_graph(&self) -> Result<FactorGraph, FactorError> {
        let mut g = FactorGraph::new(vec![2; self.names.len()])?;
        for e in self.edges.iter().filter(|e| e.active) {
            let p = e.phi;
            g.add_factor(vec![e.a, e.b], vec![p[0][0], p[0][1], p[1][0], p[1][1]])?;
        }
        Ok(g)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::SceneGraphDataset;
    use std::cell::Cell;

    /// Counts every dataset query, to prove existing edges are not recomputed.
    struct Counting<'a> {
        inner: &'a SceneGraphDataset,
        queries: Cell<usize>,
    }
    impl CooccurrenceCounts for Counting<'_> {
        fn total_images(&self) -> u64 {
            self.queries.set(self.queries.get() + 1);
            self.inner.total_images()
        }
        fn label_count(&self, v: &str) -> u64 {
            self.queries.set(self.queries.get() + 1);
            self.inner.label_count(v)
        }
        fn pair_count(&self, v: &str, w: &str) -> u64 {
            self.queries.set(self.queries.get() + 1);
            self.inner.pair_count(v, w)
        }
        fn triplet_count(&self, s: &str, p: &str, o: &str) -> u64 {
            self.queries.set(self.queries.get() + 1);
            self.inner.triplet_count(s, p, o)
        }
        fn has_predicates(&self) -> bool {
            true
        }
    }

    fn s(x: &str) -> String {
        x.to_owned()
    }

    #[test]
    fn incremental_growth_queries_only_new_edges() {
        let mut d = SceneGraphDataset::new();
        d.push_image(
            &[s("Apple"), s("Table")],
            &[(s("Apple"), s("on"), s("Table"))],
        )
        .unwrap();
        d.push_image(&[s("Mug"), s("Table")], &[]).unwrap();
        let c = Counting {
            inner: &d,
            queries: Cell::new(0),
        };
        let mut net = MarkovNetwork::new("Apple", &c, CalcPhi::default());
        assert_eq!(net.node_count(), 2);
        assert_eq!(net.edges().len(), 1);

        let added = net.add_local_graph(
            &[s("Table"), s("Apple")],
            &[(s("Apple"), s("on"), s("Table"))],
            &c,
        );
        // Q - Table, plus Apple(=Q) -on- Table.
        assert_eq!(added, 2);
        assert_eq!(net.node_count(), 3);
        let edges_before = net.edges().to_vec();
        let q_before = c.queries.get();

        // The same local graph again: nothing new, no query at all.
        assert_eq!(
            net.add_local_graph(&[s("Table")], &[(s("Apple"), s("on"), s("Table"))], &c),
            0
        );
        assert_eq!(c.queries.get(), q_before);

        // A new label and relation: exactly two new edges' worth of queries.
        let added = net.add_local_graph(&[s("Mug")], &[(s("Mug"), s("near"), s("Table"))], &c);
        assert_eq!(added, 2);
        let per_cooc = 4; // label, label, pair, total
        let per_pred = 4; // label, label, pair, triplet
        assert_eq!(c.queries.get() - q_before, per_cooc + per_pred);
        assert_eq!(&net.edges()[..edges_before.len()], &edges_before[..]);
        assert_eq!(net.node("Mug"), Some(3));
        assert_eq!(net.node("Apple"), Some(Q_NODE));
        let g = net.to_factor_graph().unwrap();
        assert_eq!(g.var_count(), 4);
        assert_eq!(g.factors().len(), 5);
    }
}
