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

/// How Algorithm 2's counts become an edge's potential (`docs/design.md` §5). Every reading
/// keeps the pseudo-count of [`CalcPhi::pseudo_count`] on every cell.
///
/// * [`Potentials::Joint`] (the original Table I's): all four cells divided by `m`, the
///   fourth being `#(v, v', not epsilon)` on predicate edges and `N - m` ("neither") on
///   co-occurrence edges ([`CalcPhi::counts`]). Summing a free label out of its `Q - v` edge
///   leaves `Q` with its prior odds, so every free label re-applies them: in a star network
///   `lambda` is an unnormalised naive-Bayes product. Kept as the ablation that reproduces
///   the original Table I.
/// * [`Potentials::Conditional`] (the default: the paper's intent, as `docs/design.md` §5 reads it): the
///   counts `#(v, v', epsilon)`, `#(v' without v)`, `#(v without v')` and `N - m` normalised
///   row by row into `P(child | parent)`, the parent being the side nearer the target (see
///   [`crate::network`]), with `Q`'s prior `#Q / N` placed once on the `Q - Q'` edge. A free
///   label is neutral, a clamped one multiplies `Q`'s odds by `P(v | Q) / P(v | not Q)`, and
///   `lambda` is a probability.
/// * [`Potentials::Literal`]: Algorithm 2 word for word, all four cells divided by `m` with the
///   fourth "v and v' but not epsilon" also on co-occurrence edges, where it is 0 (the
///   pseudo-count aside). Clamping a co-occurring label then *lowers* `Q`'s marginal by
///   `P(v | Q)`; kept to show why the literal reading cannot be meant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Potentials {
    #[default]
    Conditional,
    Joint,
    Literal,
}

impl Potentials {
    pub const ALL: [Potentials; 3] = [
        Potentials::Conditional,
        Potentials::Joint,
        Potentials::Literal,
    ];

    /// The CLI spelling (`--potentials conditional|joint|literal`).
    pub fn as_str(self) -> &'static str {
        match self {
            Potentials::Conditional => "conditional",
            Potentials::Joint => "joint",
            Potentials::Literal => "literal",
        }
    }
}

impl std::fmt::Display for Potentials {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for Potentials {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Potentials::ALL
            .into_iter()
            .find(|p| p.as_str() == s)
            .ok_or_else(|| {
                format!("unknown potentials {s:?}; expected conditional, joint or literal")
            })
    }
}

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

    /// The four counts of an edge as `potentials` reads them (see [`Potentials`]): for
    /// [`Potentials::Joint`] exactly [`CalcPhi::counts`]; for [`Potentials::Conditional`] the
    /// fourth cell is `N - m` on every edge; for [`Potentials::Literal`] it is
    /// `#(v, v', not epsilon)` on every edge (0 on co-occurrence edges and on every edge of a
    /// source without predicates). `counts[x_v][x_w]`, `m = #(v or w)` as before.
    pub fn counts_for(
        potentials: Potentials,
        data: &(impl CooccurrenceCounts + ?Sized),
        v: &str,
        relation: &Relation,
        w: &str,
    ) -> EdgeCounts {
        let mut c = Self::counts(data, v, relation, w);
        match potentials {
            Potentials::Joint => {}
            Potentials::Conditional => {
                c.counts[0][0] = data.total_images().saturating_sub(c.m);
            }
            Potentials::Literal => {
                let both = c.m - c.counts[0][1] - c.counts[1][0];
                c.counts[0][0] = both - c.counts[1][1];
            }
        }
        c
    }

    /// `P(w = x_w | v = x_v)` as a table `[x_v][x_w]` (each row sums to 1), from counts in the
    /// `[x_v][x_w]` layout of [`EdgeCounts`], with the pseudo-count on every cell. With
    /// `given_first == false` the conditioning side is `w`: the result is `P(v = x_v | w = x_w)`,
    /// still indexed `[x_v][x_w]` (each column sums to 1).
    pub fn conditional(&self, c: &EdgeCounts, given_first: bool) -> PairPotential {
        let a = self.pseudo_count;
        let n = |i: usize, j: usize| c.counts[i][j] as f64 + a;
        let mut p = [[0.0; 2]; 2];
        if given_first {
            for (i, row) in p.iter_mut().enumerate() {
                let z = n(i, 0) + n(i, 1);
                *row = [n(i, 0) / z, n(i, 1) / z];
            }
        } else {
            let z = [n(0, 0) + n(1, 0), n(0, 1) + n(1, 1)];
            p = [
                [n(0, 0) / z[0], n(0, 1) / z[1]],
                [n(1, 0) / z[0], n(1, 1) / z[1]],
            ];
        }
        p
    }

    /// `Q`'s prior `[P(Q = 0), P(Q = 1)]` from `#Q` of `N` images, with the pseudo-count:
    /// `P(Q = 1) = (#Q + alpha) / (N + 2 alpha)`.
    pub fn prior(&self, count: u64, total: u64) -> [f64; 2] {
        let a = self.pseudo_count;
        let total = total.max(count);
        let z = total as f64 + 2.0 * a;
        [((total - count) as f64 + a) / z, (count as f64 + a) / z]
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
