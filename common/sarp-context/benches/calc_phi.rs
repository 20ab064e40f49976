//! CALC phi on 100,000 synthetic images: the bitmap index against a naive scan over the images,
//! in the same run. Prints the time per edge potential of both and the ratio.

use std::collections::HashSet;
use std::hint::black_box;
use std::time::Instant;

use sarp_context::synthetic::random_records;
use sarp_context::{CalcPhi, ImageRecord, Relation, SceneGraphDataset};

/// The reference: one pass over all images per edge, counting Algorithm 2's cells directly.
fn naive_counts(records: &[ImageRecord], v: &str, p: &str, w: &str) -> ([[u64; 2]; 2], u64) {
    let (mut c, mut m) = ([[0u64; 2]; 2], 0u64);
    for r in records {
        let hv = r.labels.iter().any(|l| l == v);
        let hw = r.labels.iter().any(|l| l == w);
        if !(hv || hw) {
            continue;
        }
        m += 1;
        match (hv, hw) {
            (true, true) => {
                let t = r
                    .triplets
                    .iter()
                    .any(|(a, b, o)| a == v && b == p && o == w);
                if t {
                    c[1][1] += 1
                } else {
                    c[0][0] += 1
                }
            }
            (true, false) => c[1][0] += 1,
            (false, true) => c[0][1] += 1,
            _ => {}
        }
    }
    (c, m)
}

fn main() {
    let n = 100_000;
    let t0 = Instant::now();
    let records = random_records(n, 300, 42);
    let ds = match SceneGraphDataset::from_records(&records) {
        Ok(d) => d,
        Err(e) => {
            eprintln!("building the dataset: {e}");
            std::process::exit(1);
        }
    };
    println!(
        "dataset: {} images, {} labels, built in {:.3} s",
        ds.image_count(),
        ds.labels().len(),
        t0.elapsed().as_secs_f64()
    );
    // Edges: distinct triplets as they occur, rare and frequent labels alike.
    let mut seen = HashSet::new();
    let edges: Vec<(String, String, String)> = records
        .iter()
        .flat_map(|r| r.triplets.iter().cloned())
        .filter(|t| seen.insert(t.clone()))
        .step_by(7)
        .take(500)
        .collect();
    let calc = CalcPhi::default();

    let reps = 20;
    let t0 = Instant::now();
    for _ in 0..reps {
        for (v, p, w) in &edges {
            black_box(calc.phi(&ds, v, &Relation::Predicate(p.clone()), w));
        }
    }
    let indexed = t0.elapsed().as_secs_f64() / (reps * edges.len()) as f64;

    let naive_edges = &edges[..50];
    let t0 = Instant::now();
    for (v, p, w) in naive_edges {
        black_box(naive_counts(&records, v, p, w));
    }
    let naive = t0.elapsed().as_secs_f64() / naive_edges.len() as f64;

    // Same counts both ways.
    for (v, p, w) in naive_edges {
        let c = CalcPhi::counts(&ds, v, &Relation::Predicate(p.clone()), w);
        let (nc, nm) = naive_counts(&records, v, p, w);
        if c.counts != nc || c.m != nm {
            eprintln!("MISMATCH on ({v}, {p}, {w}): index {c:?}, naive {nc:?} m {nm}");
            std::process::exit(1);
        }
    }
    println!(
        "CALC phi per edge: index {:.2} us ({} edges x {reps}), naive scan {:.2} us ({} edges); ratio {:.0}x",
        indexed * 1e6,
        edges.len(),
        naive * 1e6,
        naive_edges.len(),
        naive / indexed
    );
}
