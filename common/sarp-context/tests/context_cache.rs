//! The context model's cache gives the answers of the full computation, to the bit: the
//! network updated in place equals the one built afresh, and `ContextCache` answers as
//! `graph_lambda` and `graph_prior` do while a graph grows, forgets and is replaced.

use nalgebra::{Isometry3, Point3};
use proptest::prelude::*;
use sarp_context::synthetic::random_dataset;
use sarp_context::{
    context_network, graph_lambda, graph_prior, ContextCache, ContextOptions, GraphQuery,
    Potentials, Topology,
};
use sarp_fusion::{FusionConfig, GlobalGraph, MissForgetting};
use sarp_wire::{Detection, LocalSceneGraph, Relation};

const LABELS: usize = 12;

fn label(i: usize) -> String {
    format!("L{i}")
}

fn every_option() -> Vec<ContextOptions> {
    let mut all = Vec::new();
    for topology in Topology::ALL {
        for potentials in [
            Potentials::Conditional,
            Potentials::Joint,
            Potentials::Literal,
        ] {
            all.push(ContextOptions {
                topology,
                potentials,
                ..ContextOptions::default()
            });
        }
    }
    all
}

type Triplets = Vec<(String, String, String)>;

fn triplets_of(picks: &[(usize, bool, usize)]) -> Triplets {
    let mut t: Triplets = picks
        .iter()
        .map(|&(s, on, o)| {
            (
                label(s),
                if on { "on" } else { "near" }.to_owned(),
                label(o),
            )
        })
        .collect();
    t.sort();
    t.dedup();
    t
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// Whatever the triplets come and go, a network whose relations are replaced in place is
    /// the network built afresh from the same labels and triplets, field for field, in every
    /// topology and with every potentials.
    #[test]
    fn replaced_relations_build_the_fresh_network(
        target in 0usize..LABELS,
        sets in prop::collection::vec(prop::collection::vec((0usize..LABELS, any::<bool>(), 0usize..LABELS), 0..30), 1..8),
    ) {
        let data = random_dataset(300, LABELS, 7);
        let labels: Vec<String> = (0..LABELS).map(label).collect();
        let target = label(target);
        for options in every_option() {
            let mut kept = context_network(&data, &target, &labels, &triplets_of(&sets[0]), &options);
            for picks in &sets[1..] {
                let triplets = triplets_of(picks);
                kept.replace_relations(&triplets, &data);
                let fresh = context_network(&data, &target, &labels, &triplets, &options);
                prop_assert_eq!(&kept, &fresh);
            }
        }
    }
}

fn image(
    seq: u64,
    objects: &[(usize, f64, f64)],
    rng_rel: &[(usize, bool, usize)],
) -> LocalSceneGraph {
    let n = objects.len();
    LocalSceneGraph {
        robot_id: "r1".into(),
        seq,
        stamp_ns: seq,
        pose: Isometry3::identity(),
        detections: objects
            .iter()
            .map(|&(l, x, z)| Detection {
                label: label(l),
                score: 0.9,
                bbox_xyxy: [0.0; 4],
                centroid_camera: Point3::new(x, 0.5, z),
            })
            .collect(),
        relations: rng_rel
            .iter()
            .filter(|(s, _, o)| n > 0 && s % n != o % n)
            .map(|&(s, on, o)| Relation {
                subject: (s % n) as u32,
                predicate: if on { "on" } else { "near" }.into(),
                object: (o % n) as u32,
                score: 0.9,
            })
            .collect(),
    }
}

type Image = (Vec<(usize, f64, f64)>, Vec<(usize, bool, usize)>);

fn images() -> impl Strategy<Value = Vec<Image>> {
    prop::collection::vec(
        (
            prop::collection::vec((0usize..LABELS, 0.0f64..6.0, 0.0f64..6.0), 0..8),
            prop::collection::vec((0usize..8, any::<bool>(), 0usize..8), 0..6),
        ),
        1..30,
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    /// While a graph grows and forgets (and once is replaced by its clone, as a follower's is
    /// by a snapshot), the cache's lambda and prior are the full computation's, to the bit.
    #[test]
    fn the_cache_answers_as_the_full_computation(images in images(), target in 0usize..LABELS, replace_at in 0usize..30) {
        let data = random_dataset(300, LABELS, 11);
        let mut g = GlobalGraph::new(FusionConfig {
            forget_after_images: Some(4),
            misses: Some(MissForgetting { real_hit_rate: 0.5, false_hit_rate: 0.2, evidence: 1.5, ..MissForgetting::default() }),
            ..FusionConfig::default()
        })
        .unwrap();
        let positions: Vec<Point3<f64>> = (0..6).map(|k| Point3::new(f64::from(k % 3) * 2.0 + 1.0, 0.0, f64::from(k / 3) * 3.0 + 1.5)).collect();
        let target = label(target);
        let query = GraphQuery { target: &target, positions: &positions, radius_m: 1.5 };
        let mut caches: Vec<ContextCache> = every_option().iter().map(|_| ContextCache::new()).collect();
        for (seq, (objects, rels)) in images.iter().enumerate() {
            g.fuse(&image(seq as u64, objects, rels)).unwrap();
            if seq == replace_at {
                g = g.clone();
            }
            for (options, cache) in every_option().iter().zip(&mut caches) {
                let full = graph_lambda(&data, &g, &query, options).unwrap();
                let kept = cache.lambda(&data, &g, &query, options).unwrap();
                prop_assert_eq!(kept, full);
                prop_assert_eq!(cache.prior(&data, &g, &query), graph_prior(&data, &g, &query));
            }
        }
    }
}
