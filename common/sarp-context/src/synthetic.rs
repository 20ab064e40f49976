//! Seeded synthetic inputs for tests, benches and cross-checks: random factor graphs (trees and
//! loopy graphs) and a random scene-graph dataset. Deterministic given the seed (ChaCha8).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::dataset::{ImageRecord, SceneGraphDataset};
use crate::factor_graph::FactorGraph;

fn table(rng: &mut ChaCha8Rng, size: usize, strength: f64) -> Vec<f64> {
    // exp(strength * N(0,1)-ish): strength controls how far from uniform the factor is.
    (0..size)
        .map(|_| (strength * (rng.gen::<f64>() * 2.0 - 1.0)).exp())
        .collect()
}

/// A random tree over `n` variables (cardinalities 2..=max_card), with a unary factor on every
/// variable and a pairwise factor per tree edge.
pub fn random_tree(n: usize, max_card: usize, seed: u64) -> FactorGraph {
    random_graph(n, max_card, 0, 1.0, seed)
}

/// A random tree plus up to `extra_edges` extra pairwise factors between pairs not yet joined
/// (each adds a loop);
/// `strength` scales the log-potentials (larger is harder for loopy BP).
pub fn random_graph(
    n: usize,
    max_card: usize,
    extra_edges: usize,
    strength: f64,
    seed: u64,
) -> FactorGraph {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let max_card = max_card.max(2);
    let cards: Vec<usize> = (0..n).map(|_| rng.gen_range(2..=max_card)).collect();
    // `cards` are all >= 2, so construction and every factor below are valid.
    let mut g = FactorGraph::new(cards.clone()).unwrap_or_default();
    for (v, &c) in cards.iter().enumerate() {
        let t = table(&mut rng, c, strength);
        let _ = g.add_factor(vec![v], t);
    }
    let mut pairs = std::collections::HashSet::new();
    for v in 1..n {
        let u = rng.gen_range(0..v);
        pairs.insert((u, v));
        let t = table(&mut rng, cards[u] * cards[v], strength);
        let _ = g.add_factor(vec![u, v], t);
    }
    // Extra edges join pairs not yet joined (no parallel factors), while such pairs remain.
    let mut added = 0;
    let mut attempts = 0;
    while n >= 3 && added < extra_edges && attempts < 100 * (extra_edges + 1) {
        attempts += 1;
        let a = rng.gen_range(0..n);
        let b = rng.gen_range(0..n);
        let key = (a.min(b), a.max(b));
        if a == b || !pairs.insert(key) {
            continue;
        }
        let t = table(&mut rng, cards[a] * cards[b], strength);
        let _ = g.add_factor(vec![a, b], t);
        added += 1;
    }
    g
}

/// `n` random images over `labels` label names (`L0`, `L1`, ...) with Zipf-like label
/// frequencies and `on`/`near` triplets between labels of the same image.
pub fn random_records(n: usize, labels: usize, seed: u64) -> Vec<ImageRecord> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let labels = labels.max(1);
    (0..n)
        .map(|_| {
            let k = rng.gen_range(1..=8usize);
            let mut ls: Vec<usize> = (0..k)
                .map(|_| {
                    // P(label i) ~ 1/(i+1): inverse-CDF on a log scale.
                    let u: f64 = rng.gen();
                    (((labels as f64 + 1.0).powf(u) - 1.0) as usize).min(labels - 1)
                })
                .collect();
            ls.sort_unstable();
            ls.dedup();
            let mut triplets = Vec::new();
            for w in ls.windows(2) {
                if rng.gen_bool(0.5) {
                    let p = if rng.gen_bool(0.5) { "on" } else { "near" };
                    triplets.push((format!("L{}", w[1]), p.to_owned(), format!("L{}", w[0])));
                }
            }
            ImageRecord {
                labels: ls.iter().map(|i| format!("L{i}")).collect(),
                triplets,
                source: None,
                scene: None,
            }
        })
        .collect()
}

/// [`random_records`] loaded into an index.
pub fn random_dataset(n: usize, labels: usize, seed: u64) -> SceneGraphDataset {
    let mut d = SceneGraphDataset::new();
    for r in random_records(n, labels, seed) {
        // n is far below u32::MAX in every use; an overflow would only stop adding images.
        if d.push_image(&r.labels, &r.triplets).is_err() {
            break;
        }
    }
    d
}
