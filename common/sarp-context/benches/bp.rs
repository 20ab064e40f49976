//! Belief propagation on networks of 20, 100 and 500 nodes, against references in the same run:
//! exact variable elimination on the same trees, and for the SARP use (`lambda(l)` for many
//! locations) the one-call warm-started `likelihoods` against cold-start BP per location.

use std::hint::black_box;
use std::time::Instant;

use sarp_context::synthetic::{random_dataset, random_graph, random_tree};
use sarp_context::{
    bp_marginals, exact_marginals, likelihoods_with, BpOptions, CalcPhi, MarkovNetwork, Q_NODE,
};

/// Mean seconds per call over `reps >= 1` calls, and the last call's result.
fn time<T>(reps: usize, mut f: impl FnMut() -> T) -> (f64, T) {
    let t0 = Instant::now();
    let mut last = black_box(f());
    for _ in 1..reps {
        last = black_box(f());
    }
    (t0.elapsed().as_secs_f64() / reps.max(1) as f64, last)
}

fn main() {
    let opts = BpOptions::default();
    println!(
        "{:>6} {:>8} {:>12} {:>6} {:>12} {:>8} {:>10}",
        "nodes", "graph", "bp_ms", "iters", "exact_ms", "ratio", "max_diff"
    );
    for &n in &[20usize, 100, 500] {
        for (kind, g) in [
            ("tree", random_tree(n, 3, n as u64)),
            ("loopy", random_graph(n, 3, n / 10, 0.5, n as u64 + 1)),
        ] {
            let reps = (20_000 / n).max(5);
            let (bp_t, bp) = time(reps, || bp_marginals(&g, &[], &opts));
            let bp = match bp {
                Ok(r) => r,
                Err(e) => {
                    eprintln!("bp failed: {e}");
                    std::process::exit(1);
                }
            };
            // Exact inference on 500-node loopy graphs takes minutes: skip it there.
            if kind == "loopy" && n > 100 {
                println!(
                    "{n:>6} {kind:>8} {:>12.4} {:>6} {:>12} {:>8} {:>10}",
                    bp_t * 1e3,
                    bp.iterations,
                    "skipped",
                    "-",
                    "-"
                );
                continue;
            }
            let (ex_t, ex) = time(1, || exact_marginals(&g, &[]));
            let (ex_ms, ratio, diff) = match ex {
                Ok(ex) => {
                    let d = ex
                        .iter()
                        .flatten()
                        .zip(bp.marginals.iter().flatten())
                        .map(|(a, b)| (a - b).abs())
                        .fold(0.0, f64::max);
                    (
                        format!("{:.3}", ex_t * 1e3),
                        format!("{:.1}x", ex_t / bp_t),
                        format!("{d:.1e}"),
                    )
                }
                Err(e) => (format!("({e})"), "-".into(), "-".into()),
            };
            println!(
                "{n:>6} {kind:>8} {:>12.4} {:>6} {ex_ms:>12} {ratio:>8} {diff:>10}{}",
                bp_t * 1e3,
                bp.iterations,
                if bp.converged {
                    ""
                } else {
                    "  (not converged)"
                }
            );
        }
    }

    // SARP-shaped networks: Q plus n labels from a synthetic dataset, 12 locations.
    let ds = random_dataset(20_000, 600, 9);
    println!("\nlikelihoods for 12 locations (Q + labels, CALC phi potentials):");
    println!(
        "{:>6} {:>14} {:>16} {:>8}",
        "nodes", "one_call_ms", "cold_per_loc_ms", "ratio"
    );
    for &n in &[20usize, 100, 500] {
        let labels: Vec<String> = (1..n).map(|i| format!("L{i}")).collect();
        let triplets: Vec<(String, String, String)> = (1..n / 2)
            .map(|i| (format!("L{}", 2 * i), "on".to_owned(), format!("L{}", i)))
            .collect();
        let mut net = MarkovNetwork::new("L0", &ds, CalcPhi::default());
        net.add_local_graph(&labels, &triplets, &ds);
        let locs: Vec<Vec<String>> = (0..12)
            .map(|l| labels.iter().skip(l).step_by(12).take(6).cloned().collect())
            .collect();
        let (one, rep) = time(5, || likelihoods_with(&net, &locs, &opts));
        let g = match net.to_factor_graph() {
            Ok(g) => g,
            Err(e) => {
                eprintln!("{e}");
                std::process::exit(1);
            }
        };
        let (cold, vals) = time(5, || {
            locs.iter()
                .map(|l| {
                    let ev: Vec<(usize, usize)> = l
                        .iter()
                        .filter_map(|x| net.node(x))
                        .map(|v| (v, 1))
                        .collect();
                    bp_marginals(&g, &ev, &opts).map(|r| r.marginals[Q_NODE][1])
                })
                .collect::<Result<Vec<f64>, _>>()
        });
        let iters = rep.as_ref().map_or(0, |r| r.iterations);
        let diff = match (rep, vals) {
            (Ok(r), Ok(v)) => r
                .values
                .iter()
                .zip(&v)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max),
            _ => f64::NAN,
        };
        println!(
            "{:>6} {:>14.3} {:>16.3} {:>7.1}x   (max diff {diff:.1e}, {iters} sweeps in the call)",
            net.node_count(),
            one * 1e3,
            cold * 1e3,
            cold / one
        );
    }
}
