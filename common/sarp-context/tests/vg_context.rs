//! The context pipeline on the real Visual Genome co-occurrence counts (the data dir exists in CI).

use std::path::PathBuf;

use sarp_context::{
    exact_marginals, likelihoods_with, BpOptions, CalcPhi, CooccurrenceCounts, MarkovNetwork,
    TotalImages, VgCooccurrence, VgTable, Q_NODE,
};

fn data_dir() -> PathBuf {
    sarp_testkit::data_dir()
}

fn s(x: &str) -> String {
    x.to_owned()
}

#[test]
fn apple_likelihood_follows_vg_statistics() {
    let vg = VgCooccurrence::load(
        &data_dir().join("vg_cooccurrence_ai2thor.json.gz"),
        VgTable::V108,
        TotalImages::default(),
    )
    .unwrap();
    let mut net = MarkovNetwork::new("Apple", &vg, CalcPhi::default());
    let labels = [s("Bowl"), s("Plate"), s("Toilet"), s("Bed"), s("Fridge")];
    // A predicate edge: VG has no predicates, so it is read as co-occurrence.
    net.add_local_graph(&labels, &[(s("Bowl"), s("on"), s("Plate"))], &vg);
    assert_eq!(net.node_count(), 7);
    let locations = vec![
        vec![s("Bowl"), s("Plate")],
        vec![s("Toilet")],
        vec![s("Bed")],
        vec![],
        vec![s("Apple")], // the target's own label is not evidence
    ];
    let opts = BpOptions {
        tolerance: 1e-13,
        ..BpOptions::default()
    };
    let rep = likelihoods_with(&net, &locations, &opts).unwrap();
    assert!(rep.converged.iter().all(|&c| c));
    let g = net.to_factor_graph().unwrap();
    for (i, loc) in locations.iter().enumerate() {
        let ev: Vec<(usize, usize)> = net
            .evidence_nodes(loc)
            .into_iter()
            .map(|n| (n, 1))
            .collect();
        let exact = exact_marginals(&g, &ev).unwrap()[Q_NODE][1];
        // One loop (Apple, Bowl, Plate): close, not exact.
        assert!((rep.values[i] - exact).abs() < 1e-2 * exact.max(1e-300) + 1e-12);
    }
    let (bowl_plate, toilet, bed, none) =
        (rep.values[0], rep.values[1], rep.values[2], rep.values[3]);
    // Likelihood ratios follow the VG lift P(v | apple) / P(v | no apple).
    let lift = |v: &str| {
        let n = vg.total_images() as f64;
        let (a, nv, both) = (
            vg.label_count("Apple") as f64,
            vg.label_count(v) as f64,
            vg.pair_count("Apple", v) as f64,
        );
        (both / a) / ((nv - both) / (n - a))
    };
    assert!(lift("Bowl") > 1.0 && lift("Toilet") < lift("Bowl"));
    assert!(bowl_plate > none, "bowl+plate {bowl_plate} vs prior {none}");
    assert!(toilet < bowl_plate && bed < bowl_plate);
    assert_eq!(rep.values[4], none);
}
