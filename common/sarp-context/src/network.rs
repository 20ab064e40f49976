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
//! The network grows incrementally, as the paper's implementation does: adding a local scene
//! graph computes potentials only for the nodes and edges that are new; existing edges keep the
//! potential they were given.

use std::collections::{HashMap, HashSet};

use crate::calc_phi::{CalcPhi, PairPotential, Relation};
use crate::dataset::{CooccurrenceCounts, Triplet};
use crate::factor_graph::{FactorError, FactorGraph};

/// Node index of the target `Q`.
pub const Q_NODE: usize = 0;
/// Node index of the duplicate `Q'`.
pub const Q_PRIME_NODE: usize = 1;

/// One edge and its potential `phi[x_a][x_b]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Edge {
    pub a: usize,
    pub b: usize,
    pub relation: Relation,
    pub phi: PairPotential,
}

#[derive(Debug, Clone)]
pub struct MarkovNetwork {
    target: String,
    calc: CalcPhi,
    /// Node names; `names[0]` is the target, `names[1]` is `"<target>'"`.
    names: Vec<String>,
    index: HashMap<String, usize>,
    edges: Vec<Edge>,
    edge_keys: HashSet<(usize, Relation, usize)>,
}

impl MarkovNetwork {
    /// The initial network `{Q, Q'}` with the `Q - Q'` edge.
    pub fn new(target: &str, data: &(impl CooccurrenceCounts + ?Sized), calc: CalcPhi) -> Self {
        let phi = calc.phi(data, target, &Relation::CoOccurrence, target);
        let mut index = HashMap::new();
        index.insert(target.to_owned(), Q_NODE);
        let mut net = Self {
            target: target.to_owned(),
            calc,
            names: vec![target.to_owned(), format!("{target}'")],
            index,
            edges: Vec::new(),
            edge_keys: HashSet::new(),
        };
        net.edge_keys
            .insert((Q_NODE, Relation::CoOccurrence, Q_PRIME_NODE));
        net.edges.push(Edge {
            a: Q_NODE,
            b: Q_PRIME_NODE,
            relation: Relation::CoOccurrence,
            phi,
        });
        net
    }

    pub fn target(&self) -> &str {
        &self.target
    }

    /// Node of a label (`Q_NODE` for the target's label).
    pub fn node(&self, label: &str) -> Option<usize> {
        self.index.get(label).copied()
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

    fn ensure_node(&mut self, label: &str, data: &(impl CooccurrenceCounts + ?Sized)) -> usize {
        if let Some(&n) = self.index.get(label) {
            return n;
        }
        let n = self.names.len();
        self.names.push(label.to_owned());
        self.index.insert(label.to_owned(), n);
        let phi = self
            .calc
            .phi(data, &self.target, &Relation::CoOccurrence, label);
        self.edge_keys.insert((Q_NODE, Relation::CoOccurrence, n));
        self.edges.push(Edge {
            a: Q_NODE,
            b: n,
            relation: Relation::CoOccurrence,
            phi,
        });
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
        let before = self.edges.len();
        for l in labels {
            self.ensure_node(l, data);
        }
        for (s, p, o) in triplets {
            let a = self.ensure_node(s, data);
            let b = self.ensure_node(o, data);
            if a == b {
                continue;
            }
            let rel = Relation::Predicate(p.clone());
            if self.edge_keys.contains(&(a, rel.clone(), b)) {
                continue;
            }
            let phi = self.calc.phi(data, s, &rel, o);
            self.edge_keys.insert((a, rel.clone(), b));
            self.edges.push(Edge {
                a,
                b,
                relation: rel,
                phi,
            });
        }
        self.edges.len() - before
    }

    /// The network as a factor graph: variable i is node i (binary), one factor per edge.
    pub fn to_factor_graph(&self) -> Result<FactorGraph, FactorError> {
        let mut g = FactorGraph::new(vec![2; self.names.len()])?;
        for e in &self.edges {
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
