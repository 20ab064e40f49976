//! The network topologies and potential readings of `docs/design.md` §5: the
//! conditional reading's guarantees, the joint default's bit-identity with the original code,
//! and a hand-built three-waypoint scene.

use sarp_context::{
    context_lambda, context_prior, exact_marginals, likelihoods_with, BpOptions, CalcPhi,
    ContextOptions, CooccurrenceCounts, MarkovNetwork, Potentials, Relation, SceneGraphDataset,
    Topology, Q_NODE,
};

fn s(x: &str) -> String {
    x.to_owned()
}

fn t(a: &str, p: &str, b: &str) -> (String, String, String) {
    (s(a), s(p), s(b))
}

fn opts(topology: Topology, potentials: Potentials) -> ContextOptions {
    ContextOptions {
        topology,
        potentials,
        bp: BpOptions::default(),
    }
}

/// 400 kitchen-and-bathroom views: apples on counter tops, next to bowls, never with a toilet.
fn kitchen_dataset() -> SceneGraphDataset {
    let mut d = SceneGraphDataset::new();
    for i in 0..400u32 {
        let mut labels = vec![];
        let mut trip = vec![];
        if i % 2 == 0 {
            // kitchen view
            labels.push(s("CounterTop"));
            if i % 3 == 0 {
                labels.push(s("Bowl"));
            }
            if i % 4 == 0 {
                labels.push(s("Apple"));
                trip.push(t("Apple", "on", "CounterTop"));
                if i % 3 == 0 {
                    trip.push(t("Apple", "near", "Bowl"));
                }
            }
            if i % 5 == 0 {
                labels.push(s("Mug"));
                trip.push(t("Mug", "on", "CounterTop"));
            }
        } else {
            labels.push(s("Toilet"));
            if i % 3 == 0 {
                labels.push(s("Towel"));
                trip.push(t("Towel", "near", "Toilet"));
            }
            if i % 7 == 0 {
                labels.push(s("Mug"));
            }
        }
        d.push_image(&labels, &trip).unwrap();
    }
    d
}

/// A global graph with loops, parallel edges, a chain and a label D never saw.
fn busy_graph() -> (Vec<String>, Vec<(String, String, String)>) {
    let labels = ["CounterTop", "Bowl", "Mug", "Toilet", "Towel", "Spaceship"]
        .map(s)
        .to_vec();
    let triplets = vec![
        t("Apple", "on", "CounterTop"),
        t("Apple", "near", "CounterTop"),
        t("Apple", "near", "Bowl"),
        t("Bowl", "on", "CounterTop"),
        t("Mug", "on", "CounterTop"),
        t("Towel", "near", "Toilet"),
        t("Apple", "near", "Spaceship"),
        t("Mug", "near", "Apple"),
    ];
    (labels, triplets)
}

fn prior(d: &SceneGraphDataset, target: &str) -> f64 {
    CalcPhi::default().prior(d.label_count(target), d.total_images())[1]
}

fn odds(p: f64) -> f64 {
    p / (1.0 - p)
}

#[test]
fn conditional_lambda_is_a_probability() {
    let ds = sarp_context::synthetic::random_dataset(3_000, 60, 11);
    let labels: Vec<String> = (0..60).map(|i| format!("L{i}")).collect();
    let triplets: Vec<_> = (0..30)
        .map(|i| (format!("L{i}"), s("near"), format!("L{}", (i * 7 + 3) % 60)))
        .collect();
    let locations: Vec<Vec<String>> = (0..12)
        .map(|k| (0..5).map(|j| format!("L{}", (k * 5 + j) % 60)).collect())
        .collect();
    for topology in Topology::ALL {
        for target in ["L0", "L17", "L59", "Unknown"] {
            let lam = context_lambda(
                &ds,
                target,
                &labels,
                &triplets,
                &locations,
                &opts(topology, Potentials::Conditional),
            )
            .unwrap();
            assert!(lam.converged);
            assert!(
                lam.values.iter().all(|v| (0.0..=1.0).contains(v)),
                "{topology} {target}: {:?}",
                lam.values
            );
        }
    }
}

#[test]
fn without_evidence_q_keeps_its_prior_whatever_the_network_holds() {
    let d = kitchen_dataset();
    let (labels, triplets) = busy_graph();
    let p = prior(&d, "Apple");
    for topology in Topology::ALL {
        let lam = context_lambda(
            &d,
            "Apple",
            &labels,
            &triplets,
            &[vec![], vec![s("Spaceship")], vec![s("Apple")]],
            &opts(topology, Potentials::Conditional),
        )
        .unwrap();
        for v in &lam.values {
            assert!((v - p).abs() < 1e-12, "{topology}: {v} vs prior {p}");
        }
        // And exactly, by enumeration, on the network itself.
        let mut net = MarkovNetwork::with_options(
            "Apple",
            &d,
            CalcPhi::default(),
            topology,
            Potentials::Conditional,
        );
        net.add_local_graph(&labels, &triplets, &d);
        let g = net.to_factor_graph().unwrap();
        assert!(g.is_forest());
        let exact = exact_marginals(&g, &[]).unwrap()[Q_NODE][1];
        assert!(
            (exact - p).abs() < 1e-12,
            "{topology}: exact {exact} vs {p}"
        );
    }
    // The joint ablation does not have this property: in the star every free label
    // re-applies the prior odds.
    let mut net = MarkovNetwork::new("Apple", &d, CalcPhi::default());
    net.add_local_graph(&labels, &triplets, &d);
    let joint = likelihoods_with(&net, &[vec![]], &BpOptions::default()).unwrap();
    assert!(joint.values[0] < p / 10.0, "{} vs {p}", joint.values[0]);
}

#[test]
fn one_clamped_label_moves_q_odds_by_its_likelihood_ratio() {
    let d = kitchen_dataset();
    let a = CalcPhi::default().pseudo_count;
    let n = d.total_images() as f64;
    let nq = d.label_count("Apple") as f64;
    for v in ["CounterTop", "Bowl", "Toilet", "Mug"] {
        // Star: the co-occurrence edge Q - v.
        let both = d.pair_count("Apple", v) as f64;
        let nv = d.label_count(v) as f64;
        let m = nq + nv - both;
        let lr = ((both + a) / (nq + 2.0 * a)) / ((nv - both + a) / (n - nq + 2.0 * a));
        let lam = context_lambda(
            &d,
            "Apple",
            &[s(v)],
            &[],
            &[vec![], vec![s(v)]],
            &opts(Topology::Star, Potentials::Conditional),
        )
        .unwrap();
        let moved = odds(lam.values[1]) / odds(lam.values[0]);
        assert!((moved / lr - 1.0).abs() < 1e-9, "{v}: {moved} vs {lr}");
        // Pseudo-count aside, it is the raw ratio P(v | Q) / P(v | not Q).
        let raw = (both / nq) / ((nv - both) / (n - nq));
        if both > 0.0 {
            assert!(
                (moved / raw - 1.0).abs() < 0.05,
                "{v}: {moved} vs raw {raw}"
            );
        } else {
            assert!(moved < 0.05, "{v}: never with an apple, yet x{moved}");
        }
        assert!(m > 0.0);
    }
    // Paper: the relation "Apple on CounterTop" with its predicate counts.
    let c = CalcPhi::counts_for(
        Potentials::Conditional,
        &d,
        "Apple",
        &Relation::Predicate(s("on")),
        "CounterTop",
    );
    let f = |x: u64| x as f64 + a;
    let lr = (f(c.counts[1][1]) / (f(c.counts[1][1]) + f(c.counts[1][0])))
        / (f(c.counts[0][1]) / (f(c.counts[0][1]) + f(c.counts[0][0])));
    let lam = context_lambda(
        &d,
        "Apple",
        &[s("CounterTop")],
        &[t("Apple", "on", "CounterTop")],
        &[vec![], vec![s("CounterTop")]],
        &opts(Topology::Paper, Potentials::Conditional),
    )
    .unwrap();
    let moved = odds(lam.values[1]) / odds(lam.values[0]);
    assert!((moved / lr - 1.0).abs() < 1e-9, "paper: {moved} vs {lr}");
    assert!(lr > 1.5, "counter tops should favour apples: {lr}");
}

#[test]
fn paper_network_ties_labels_only_through_the_targets_relations() {
    let d = kitchen_dataset();
    // Toilet is a label of the graph but no relation ties it to the apple.
    let lam = context_lambda(
        &d,
        "Apple",
        &[s("Toilet"), s("CounterTop")],
        &[t("Apple", "on", "CounterTop")],
        &[vec![], vec![s("Toilet")]],
        &opts(Topology::Paper, Potentials::Conditional),
    )
    .unwrap();
    assert_eq!(lam.values[0], lam.values[1]);
    // The star ties it: the toilet lowers the apple's probability.
    let lam = context_lambda(
        &d,
        "Apple",
        &[s("Toilet"), s("CounterTop")],
        &[t("Apple", "on", "CounterTop")],
        &[vec![], vec![s("Toilet")]],
        &opts(Topology::Star, Potentials::Conditional),
    )
    .unwrap();
    assert!(lam.values[1] < lam.values[0] / 10.0, "{:?}", lam.values);
}

#[test]
fn literal_potentials_lower_q_when_a_cooccurring_label_is_clamped() {
    let d = kitchen_dataset();
    // A third of the apples' views have a bowl: clamping it multiplies Q's odds by about
    // P(bowl | apple) = 1/3 (and by about 1 for not-Q), although bowls favour apples.
    let mut net = MarkovNetwork::with_options(
        "Apple",
        &d,
        CalcPhi::default(),
        Topology::Star,
        Potentials::Literal,
    );
    net.add_local_graph(&[s("Bowl")], &[], &d);
    let rep = likelihoods_with(&net, &[vec![], vec![s("Bowl")]], &BpOptions::default()).unwrap();
    let moved = odds(rep.values[1]) / odds(rep.values[0]);
    let p_bowl = d.pair_count("Apple", "Bowl") as f64 / d.label_count("Apple") as f64;
    assert!((moved / p_bowl - 1.0).abs() < 0.05, "x{moved} vs {p_bowl}");
    // And through context_lambda (max-scaled, as today): the bowl's location is the lower.
    let lam = context_lambda(
        &d,
        "Apple",
        &[s("Bowl")],
        &[],
        &[vec![], vec![s("Bowl")]],
        &opts(Topology::Star, Potentials::Literal),
    )
    .unwrap();
    assert!(lam.values[1] < lam.values[0], "{:?}", lam.values);
}

/// Three waypoints, uniform belief, the apple detected at one of them: Algorithm 1's bias
/// `b' = eta lambda .* b` with the paper's network and conditional potentials.
#[test]
fn three_waypoint_scene_biases_toward_cooccurring_and_away_from_foreign_context() {
    let d = kitchen_dataset();
    let o = ContextOptions::paper();
    let at = [
        vec![s("CounterTop"), s("Bowl")],
        vec![s("Toilet"), s("Towel")],
        vec![s("Mug")],
    ];
    let bias = |lam: &[f64]| {
        let z: f64 = lam.iter().sum();
        lam.iter().map(|l| l / z).collect::<Vec<f64>>()
    };
    // Detected at waypoint 0, next to a counter top and a bowl.
    let labels: Vec<String> = at.iter().flatten().cloned().collect();
    let near_kitchen = [
        t("Apple", "on", "CounterTop"),
        t("Apple", "near", "Bowl"),
        t("Towel", "near", "Toilet"),
    ];
    let lam = context_lambda(&d, "Apple", &labels, &near_kitchen, &at, &o).unwrap();
    let b = bias(&lam.values);
    eprintln!("kitchen detection: lambda {:?} b' {b:?}", lam.values);
    assert!(b[0] > 1.0 / 3.0 && b[0] > b[1] && b[0] > b[2], "{b:?}");
    assert!((lam.values[2] - prior(&d, "Apple")).abs() < 1e-12);
    // Detected at waypoint 1, next to a toilet and a towel (never with an apple in D).
    let near_bathroom = [t("Apple", "near", "Toilet"), t("Apple", "near", "Towel")];
    let lam = context_lambda(&d, "Apple", &labels, &near_bathroom, &at, &o).unwrap();
    let b = bias(&lam.values);
    eprintln!("bathroom detection: lambda {:?} b' {b:?}", lam.values);
    assert!(b[1] < 1.0 / 3.0 && b[1] < b[0] && b[1] < b[2], "{b:?}");
}

#[test]
fn legacy_options_reproduce_the_original_lambda_bit_for_bit() {
    let d = kitchen_dataset();
    let (labels, triplets) = busy_graph();
    let locations = vec![
        vec![s("CounterTop"), s("Bowl")],
        vec![s("Toilet")],
        vec![],
        vec![s("Mug"), s("Towel")],
    ];
    let got = context_lambda(
        &d,
        "Apple",
        &labels,
        &triplets,
        &locations,
        &ContextOptions::legacy(),
    )
    .unwrap();
    // The original code path, inlined.
    let (mut l, mut tr) = (labels.clone(), triplets.clone());
    l.sort();
    l.dedup();
    tr.sort();
    tr.dedup();
    let mut net = MarkovNetwork::new("Apple", &d, CalcPhi::default());
    net.add_local_graph(&l, &tr, &d);
    for e in net.edges() {
        let (va, vb) = (&net.node_names()[e.a], &net.node_names()[e.b]);
        let vb = if e.b == 1 { va } else { vb };
        assert_eq!(e.phi, CalcPhi::default().phi(&d, va, &e.relation, vb));
    }
    let rep = likelihoods_with(&net, &locations, &BpOptions::default()).unwrap();
    let max = rep
        .log_values
        .iter()
        .copied()
        .fold(f64::NEG_INFINITY, f64::max);
    let want: Vec<f64> = rep.log_values.iter().map(|x| (x - max).exp()).collect();
    assert_eq!(got.values, want);
    assert_eq!(ContextOptions::legacy().topology, Topology::Star);
    assert_eq!(ContextOptions::legacy().potentials, Potentials::Joint);
}

/// The default is the paper's network with conditional potentials, what the inference service
/// runs, so that whoever takes the default (a bench, a test) computes what the service does.
#[test]
fn default_options_are_the_papers() {
    assert_eq!(ContextOptions::default(), ContextOptions::paper());
    assert_eq!(ContextOptions::default().topology, Topology::default());
    assert_eq!(ContextOptions::default().potentials, Potentials::default());
}

#[test]
fn context_prior_is_the_star_conditional_posterior() {
    let d = kitchen_dataset();
    let locations = vec![
        vec![s("CounterTop"), s("Bowl"), s("Mug")],
        vec![s("Toilet"), s("Towel")],
        vec![],
        vec![s("Spaceship"), s("Apple")],
    ];
    let lam0 = context_prior(&d, "Apple", &locations);
    let labels: Vec<String> = locations.iter().flatten().cloned().collect();
    let bp = context_lambda(
        &d,
        "Apple",
        &labels,
        &[],
        &locations,
        &opts(Topology::Star, Potentials::Conditional),
    )
    .unwrap();
    for (a, b) in lam0.iter().zip(&bp.values) {
        assert!((a - b).abs() < 1e-12, "{lam0:?} vs {:?}", bp.values);
    }
    let p = prior(&d, "Apple");
    assert!(lam0.iter().all(|v| (0.0..=1.0).contains(v)));
    assert!(lam0[0] > p && lam0[1] < p);
    assert!((lam0[2] - p).abs() < 1e-15 && (lam0[3] - p).abs() < 1e-15);
}

#[test]
fn option_names_parse_and_print() {
    for t in Topology::ALL {
        assert_eq!(t.as_str().parse::<Topology>().unwrap(), t);
    }
    for p in Potentials::ALL {
        assert_eq!(p.as_str().parse::<Potentials>().unwrap(), p);
    }
    assert!("tree".parse::<Topology>().is_err());
    assert!("joint ".parse::<Potentials>().is_err());
}
