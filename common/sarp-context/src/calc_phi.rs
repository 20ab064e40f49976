//! CALC phi (paper Algorithm 2): the four potential values of one Markov-network edge.
//!
//! For an edge `(v, epsilon, v')`, with `m = #images containing v or v'`:
//!
//! | cell | count (predicate edge, Algorithm 2 as written) |
//! |------|-----------------------------------------------|
//! | `phi[1][1]` | `#(v, v', epsilon)` |
//! | `phi[0][0]` | `#(v, v', not epsilon)` |
//! | `phi[0][1]` | `#(v' without v)` |
//! | `phi[1][0]` | `#(v without v')` |
//!
//! each divided by `m`. Since a triplet's labels are labels of its image, these four sets
//! partition the `m` images, so a predicate edge's potential is a distribution.
//!
//! **Co-occurrence edges.** The `Q - v` edges of the network carry no predicate, and neither does
//! any edge over the Visual Genome pair matrix, where "v, v' and epsilon" reads as "v and v'".
//! For them Algorithm 2's `phi00` ("v and v' but not epsilon") would be the empty set by
//! definition, a constant that says nothing. We read `phi00` there as the paper's text defines
//! `v^0, v'^0`: images containing *neither* v nor v', `N - m`, with `N` the source's
//! [`CooccurrenceCounts::total_images`]. This has the useful property that summing an
//! unobserved label out of its `Q - v` edge leaves `Q` with its dataset prior
//! (`#Q : #not Q`), while observing the label gives `#(v, Q) : #(v, not Q)`.
//!
//! **Pseudo-count.** Every cell is `(count + alpha) / (m + 4 alpha)` with `alpha = 0.5`
//! ([`DEFAULT_PSEUDO_COUNT`], the Jeffreys prior for a 2x2 table): no potential is 0, so no
//! evidence is impossible and belief propagation never divides by zero, and a pair never seen
//! in `D` (m = 0) gets a flat potential instead of 0/0. The denominator keeps the predicate-edge
//! table a distribution; the scale of a potential does not change any marginal.

use crate::dataset::CooccurrenceCounts;

/// The pseudo-count added to every cell, see the module docs.
pub const DEFAULT_PSEUDO_COUNT: f64 = 0.5;

/// What an edge of the Markov network stands for.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Relation {
    /// An observed scene-graph relation `(v, predicate, v')`.
    Predicate(String),
    /// Co-location without a predicate (the `Q - v` and `Q - Q'` edges).
    CoOccurrence,
}

/// The potential `phi[x_v][x_v']` of one edge, `x = 1` meaning "present".
pub type PairPotential = [[f64; 2]; 2];

/// The four raw counts of an edge and `m`, before the pseudo-count.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EdgeCounts {
    /// `counts[x_v][x_v']`.
    pub counts: [[u64; 2]; 2],
    pub m: u64,
}

/// CALC phi with its pseudo-count.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalcPhi {
    pub pseudo_count: f64,
}

impl Default for CalcPhi {
    fn default() -> Self {
        Self {
            pseudo_count: DEFAULT_PSEUDO_COUNT,
        }
    }
}

impl CalcPhi {
    /// The counts behind an edge's potential (four or five dataset queries).
    pub fn counts(
        data: &(impl CooccurrenceCounts + ?Sized),
        v: &str,
        relation: &Relation,
        w: &str,
    ) -> EdgeCounts {
        let nv = data.label_count(v);
        let nw = data.label_count(w);
        let both = if v == w {
            nv
        } else {
            data.pair_count(v, w).min(nv).min(nw)
        };
        let m = nv + nw - both;
        let (n11, n00) = match relation {
            Relation::Predicate(p) if data.has_predicates() => {
                let t = data.triplet_count(v, p, w).min(both);
                (t, both - t)
            }
            _ => (both, data.total_images().saturating_sub(m)),
        };
        EdgeCounts {
            counts: [[n00, nw - both], [nv - both, n11]],
            m,
        }
    }

    /// The edge potential of `(v, relation, w)`.
    pub fn phi(
        &self,
        data: &(impl CooccurrenceCounts + ?Sized),
        v: &str,
        relation: &Relation,
        w: &str,
    ) -> PairPotential {
        self.normalise(&Self::counts(data, v, relation, w))
    }

    /// Applies the pseudo-count and divides by `m`.
    pub fn normalise(&self, c: &EdgeCounts) -> PairPotential {
        let a = self.pseudo_count;
        let denom = c.m as f64 + 4.0 * a;
        let cell = |n: u64| (n as f64 + a) / denom;
        [
            [cell(c.counts[0][0]), cell(c.counts[0][1])],
            [cell(c.counts[1][0]), cell(c.counts[1][1])],
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::SceneGraphDataset;

    fn s(x: &str) -> String {
        x.to_owned()
    }

    /// Eight images, counted by hand below.
    fn hand_dataset() -> SceneGraphDataset {
        let on = |a: &str, b: &str| (s(a), s("on"), s(b));
        let mut d = SceneGraphDataset::new();
        d.push_image(&[s("Apple"), s("CounterTop")], &[on("Apple", "CounterTop")])
            .unwrap(); // 0
        d.push_image(&[s("Apple"), s("CounterTop")], &[]).unwrap(); // 1
        d.push_image(&[s("Apple")], &[]).unwrap(); // 2
        d.push_image(&[s("CounterTop"), s("Mug")], &[on("Mug", "CounterTop")])
            .unwrap(); // 3
        d.push_image(&[s("CounterTop")], &[]).unwrap(); // 4
        d.push_image(&[s("Mug")], &[]).unwrap(); // 5
        d.push_image(&[], &[]).unwrap(); // 6
        d.push_image(&[s("Apple"), s("CounterTop")], &[on("Apple", "CounterTop")])
            .unwrap(); // 7
        d
    }

    fn close(a: PairPotential, b: PairPotential) {
        for i in 0..2 {
            for j in 0..2 {
                assert!((a[i][j] - b[i][j]).abs() < 1e-15, "{a:?} vs {b:?}");
            }
        }
    }

    #[test]
    fn predicate_edge_matches_hand_count() {
        // Edge (Apple, on, CounterTop), by hand:
        //   Apple in {0,1,2,7} (4), CounterTop in {0,1,3,4,7} (5), both {0,1,7} (3)
        //   m = #(Apple or CounterTop) = {0,1,2,3,4,7} = 6
        //   n11 = #(Apple, CounterTop, "Apple on CounterTop") = {0,7} = 2
        //   n00 = #(Apple, CounterTop, not the triplet)      = {1}   = 1
        //   n01 = #(CounterTop without Apple)                 = {3,4} = 2
        //   n10 = #(Apple without CounterTop)                 = {2}   = 1
        //   with alpha = 0.5: (n + 0.5) / (6 + 2)
        //   phi00 = 1.5/8 = 0.1875, phi01 = 2.5/8 = 0.3125, phi10 = 0.1875, phi11 = 0.3125
        let d = hand_dataset();
        let rel = Relation::Predicate(s("on"));
        let c = CalcPhi::counts(&d, "Apple", &rel, "CounterTop");
        assert_eq!(c.m, 6);
        assert_eq!(c.counts, [[1, 2], [1, 2]]);
        close(
            CalcPhi::default().phi(&d, "Apple", &rel, "CounterTop"),
            [[0.1875, 0.3125], [0.1875, 0.3125]],
        );
        // Reversed direction: the triplet (CounterTop, on, Apple) is in no image.
        //   n11 = 0, n00 = both = 3, n01 = Apple w/o CounterTop = 1, n10 = CounterTop w/o Apple = 2
        let c = CalcPhi::counts(&d, "CounterTop", &rel, "Apple");
        assert_eq!(c.counts, [[3, 1], [2, 0]]);
        close(
            CalcPhi::default().phi(&d, "CounterTop", &rel, "Apple"),
            [[3.5 / 8.0, 1.5 / 8.0], [2.5 / 8.0, 0.5 / 8.0]],
        );
    }

    #[test]
    fn cooccurrence_edge_matches_hand_count() {
        // Edge (Apple, -, Mug), by hand over the 8 images (N = 8):
        //   Apple {0,1,2,7} (4), Mug {3,5} (2), both {} (0), m = 6
        //   n11 = #(Apple and Mug) = 0
        //   n00 = #(neither) = N - m = {4,6} = 2
        //   n01 = #(Mug without Apple) = 2, n10 = #(Apple without Mug) = 4
        //   phi = (n + 0.5)/8: phi00 = 2.5/8, phi01 = 2.5/8, phi10 = 4.5/8, phi11 = 0.5/8
        let d = hand_dataset();
        let c = CalcPhi::counts(&d, "Apple", &Relation::CoOccurrence, "Mug");
        assert_eq!(c.m, 6);
        assert_eq!(c.counts, [[2, 2], [4, 0]]);
        close(
            CalcPhi::default().phi(&d, "Apple", &Relation::CoOccurrence, "Mug"),
            [[0.3125, 0.3125], [0.5625, 0.0625]],
        );
        // Q - Q' (a label with itself): m = #Apple = 4, n11 = 4, n00 = 8 - 4 = 4, others 0.
        let c = CalcPhi::counts(&d, "Apple", &Relation::CoOccurrence, "Apple");
        assert_eq!((c.m, c.counts), (4, [[4, 0], [0, 4]]));
        // Unknown labels: m = 0, everything is the pseudo-count except n00 = N = 8.
        let c = CalcPhi::counts(&d, "Sofa", &Relation::Predicate(s("on")), "Bed");
        assert_eq!((c.m, c.counts), (0, [[0, 0], [0, 0]]));
        let p = CalcPhi::default().normalise(&c);
        assert!(p.iter().flatten().all(|&x| (x - 0.25).abs() < 1e-15));
    }
}
