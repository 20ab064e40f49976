//! BP against exact inference on seeded random networks.

use sarp_context::synthetic::{random_graph, random_tree};
use sarp_context::{bp_marginals, exact_marginals, BpOptions, FactorGraph, LoopyBp};

fn max_diff(a: &[Vec<f64>], b: &[Vec<f64>]) -> f64 {
    a.iter()
        .flatten()
        .zip(b.iter().flatten())
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn tight() -> BpOptions {
    BpOptions {
        tolerance: 1e-14,
        ..BpOptions::default()
    }
}

#[test]
fn trees_are_exact() {
    for seed in 0..40 {
        let n = 1 + (seed as usize * 7) % 30;
        let g = random_tree(n, 4, seed);
        assert!(g.is_forest());
        let ex = exact_marginals(&g, &[]).unwrap();
        let bp = bp_marginals(&g, &[], &tight()).unwrap();
        assert!(bp.converged, "seed {seed}");
        let d = max_diff(&bp.marginals, &ex);
        assert!(d < 1e-9, "seed {seed} n {n}: {d}");
        // With evidence on a few variables.
        let ev: Vec<(usize, usize)> = (0..n).step_by(5).map(|v| (v, 1)).collect();
        let ex = exact_marginals(&g, &ev).unwrap();
        let bp = bp_marginals(&g, &ev, &tight()).unwrap();
        let d = max_diff(&bp.marginals, &ex);
        assert!(d < 1e-9, "seed {seed} n {n} with evidence: {d}");
        for &(v, x) in &ev {
            assert_eq!(bp.marginals[v][x], 1.0);
        }
    }
}

#[test]
fn trees_skip_damping_and_converge_in_a_few_sweeps() {
    let opts = BpOptions {
        damping: 0.9, // ignored on a forest
        ..tight()
    };
    for seed in 100..110 {
        let g = random_tree(25, 3, seed);
        let bp = bp_marginals(&g, &[], &opts).unwrap();
        assert!(
            bp.converged && bp.iterations <= 6,
            "{} sweeps",
            bp.iterations
        );
        assert!(max_diff(&bp.marginals, &exact_marginals(&g, &[]).unwrap()) < 1e-9);
    }
}

#[test]
fn loopy_networks_are_close_or_say_so() {
    let (mut close, mut flagged) = (0, 0);
    for seed in 0..60u64 {
        let n = 5 + (seed as usize) % 16; // 5..=20 nodes
        let g = random_graph(n, 3, 1 + (seed as usize) % 4, 0.5, 1000 + seed);
        let ex = exact_marginals(&g, &[]).unwrap();
        let bp = bp_marginals(&g, &[], &BpOptions::default()).unwrap();
        if bp.converged {
            let d = max_diff(&bp.marginals, &ex);
            eprintln!(
                "seed {seed} n {n}: iterations {} diff {d:.2e}",
                bp.iterations
            );
            assert!(d < 1e-2, "seed {seed} n {n}: converged but off by {d}");
            close += 1;
        } else {
            flagged += 1;
        }
    }
    // The test networks are mild; most should converge (the assertion is about honesty, this
    // one about usefulness).
    assert!(close >= 50, "only {close} converged, {flagged} flagged");
}

#[test]
fn strongly_coupled_loops_report_non_convergence() {
    let mut converged = 0;
    for seed in 0..30u64 {
        // Dense, strongly coupled binary networks: BP may have no stable fixed point.
        let g = random_graph(12, 2, 40, 6.0, 5000 + seed);
        let opts = BpOptions {
            max_iterations: 300,
            ..BpOptions::default()
        };
        let bp = bp_marginals(&g, &[], &opts).unwrap();
        assert_eq!(bp.converged, bp.residual < opts.tolerance, "seed {seed}");
        if !bp.converged {
            assert_eq!(bp.iterations, opts.max_iterations, "seed {seed}");
        }
        assert!(bp.marginals.iter().flatten().all(|p| p.is_finite()));
        converged += usize::from(bp.converged);
    }
    // Both outcomes occur on these networks (21 of 30 converge when this was written), so both
    // paths are exercised.
    assert!(converged > 0 && converged < 30, "{converged}/30 converged");
}

#[test]
fn warm_start_gives_the_same_answer_faster() {
    let g = random_tree(200, 3, 7);
    let mut bp = LoopyBp::new(&g);
    let prior = bp.run(&[], &tight()).unwrap();
    let snap = bp.snapshot();
    let ev = [(10, 1), (150, 0)];
    let warm = bp.run(&ev, &tight()).unwrap();
    bp.restore(&snap);
    let cold = LoopyBp::new(&g).run(&ev, &tight()).unwrap();
    assert!(max_diff(&warm.marginals, &cold.marginals) < 1e-9);
    assert!(
        warm.iterations <= cold.iterations,
        "{} vs {}",
        warm.iterations,
        cold.iterations
    );
    assert!(prior.converged);
}

#[test]
fn higher_order_factors() {
    // A 3-variable factor plus unaries: a tree in the factor-graph sense, so BP is exact.
    let mut g = FactorGraph::new(vec![2, 3, 2]).unwrap();
    let t: Vec<f64> = (0..12).map(|i| 1.0 + ((i * 7) % 5) as f64).collect();
    g.add_factor(vec![0, 1, 2], t).unwrap();
    g.add_factor(vec![1], vec![0.2, 0.5, 0.3]).unwrap();
    g.add_factor(vec![2], vec![0.9, 0.1]).unwrap();
    let ex = exact_marginals(&g, &[]).unwrap();
    let bp = bp_marginals(&g, &[], &tight()).unwrap();
    assert!(max_diff(&bp.marginals, &ex) < 1e-12);
    let ex = exact_marginals(&g, &[(1, 2)]).unwrap();
    let bp = bp_marginals(&g, &[(1, 2)], &tight()).unwrap();
    assert!(max_diff(&bp.marginals, &ex) < 1e-12);
    // Hand check of exact: with x1 = 2 and x2 summed, p(x0) ∝ sum_x2 t[x0,2,x2] * u2[x2].
    let tv = |a: usize, b: usize, c: usize| 1.0 + (((a * 6 + b * 2 + c) * 7) % 5) as f64;
    let p0: Vec<f64> = (0..2)
        .map(|a| tv(a, 2, 0) * 0.9 + tv(a, 2, 1) * 0.1)
        .collect();
    let z = p0[0] + p0[1];
    assert!((ex[0][0] - p0[0] / z).abs() < 1e-12);
}

#[test]
fn contradictory_evidence_is_an_error() {
    let mut g = FactorGraph::new(vec![2, 2]).unwrap();
    g.add_factor(vec![0, 1], vec![1.0, 0.0, 0.0, 1.0]).unwrap();
    assert!(exact_marginals(&g, &[(0, 0), (1, 1)]).is_err());
    assert!(bp_marginals(&g, &[(0, 0), (1, 1)], &BpOptions::default()).is_err());
    assert!(exact_marginals(&g, &[(0, 0)]).is_ok());
}
