//! Fusion of the simulated detector's images of a real floor plan.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sarp_fusion::{FusionConfig, GlobalGraph};
use sarp_world::{camera_pose, DataDir, DetectorModel, World};

fn world() -> World {
    World::load(&DataDir::resolve(Some(sarp_testkit::data_dir())).unwrap()).unwrap()
}

#[test]
fn two_robots_touring_a_kitchen_build_one_instance_per_object() {
    let w = world();
    let model = DetectorModel {
        false_positive_rate: 0.0,
        ..DetectorModel::default()
    };
    for plan in ["FloorPlan1", "FloorPlan201", "FloorPlan301"] {
        let trial = w.trials(plan).next().unwrap();
        let scene = w.scene_of(trial).unwrap();
        let wps = w.waypoints(plan).unwrap();
        let mut g = GlobalGraph::new(FusionConfig::default()).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for (robot, yaw) in [("r1", 0.0), ("r2", 2.0)] {
            for (k, p) in wps.positions.iter().enumerate() {
                let local = model.observe(&scene, &camera_pose(p, yaw), robot, k as u64, &mut rng);
                g.fuse(&local).unwrap();
            }
        }
        // Objects of one label closer than about twice the match radius can merge (stacked
        // drawers 0.15 m apart, two pencils 0.5 m apart): instance hashing cannot tell them
        // apart. Every isolated object must be exactly one instance, on its true position.
        let isolated: Vec<bool> = scene
            .entities
            .iter()
            .map(|e| {
                !scene.entities.iter().any(|o| {
                    !std::ptr::eq(o, e)
                        && o.label == e.label
                        && (o.position - e.position).norm() < 1.0
                })
            })
            .collect();
        let mut nearest_use = vec![0u32; scene.entities.len()];
        for inst in g.instances() {
            let (d, e) = scene
                .entities
                .iter()
                .enumerate()
                .filter(|(_, e)| e.label == inst.label)
                .map(|(i, e)| ((e.position - inst.position).norm(), i))
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .unwrap();
            if isolated[e] {
                assert!(
                    d < 0.2,
                    "{plan}: {} is {d} m from its {}",
                    inst.id,
                    inst.label
                );
            }
            nearest_use[e] += 1;
        }
        for (e, &n) in nearest_use.iter().enumerate() {
            assert!(
                !isolated[e] || n <= 1,
                "{plan}: {} split into {n}",
                scene.entities[e].key
            );
        }
        let seeable = scene
            .entities
            .iter()
            .filter(|e| e.waypoint.is_some())
            .count();
        assert!(
            g.len() * 10 >= seeable * 7 && g.len() <= seeable,
            "{plan}: {} of {seeable}",
            g.len()
        );
    }
}

/// Fused images of a long tour: the robots visit every waypoint of FloorPlan1, round after
/// round (as the soak's fleet does), and the graph's size is taken after every round.
fn long_tour(model: &DetectorModel, config: FusionConfig, rounds: usize) -> (Vec<usize>, f64) {
    let w = world();
    let trial = w.trials("FloorPlan1").next().unwrap();
    let scene = w.scene_of(trial).unwrap();
    let wps = w.waypoints("FloorPlan1").unwrap();
    let mut g = GlobalGraph::new(config).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut sizes = Vec::new();
    let mut seq = 0;
    for round in 0..rounds {
        for (robot, yaw) in [("r1", 0.0), ("r2", 2.0)] {
            for (k, p) in wps.positions.iter().enumerate() {
                let yaw = yaw + (round * 7 + k) as f64;
                g.fuse(&model.observe(&scene, &camera_pose(p, yaw), robot, seq, &mut rng))
                    .unwrap();
                seq += 1;
            }
        }
        sizes.push(g.len());
    }
    // The real objects in view of a waypoint, with no other object of their label within
    // 1 m, that the graph still holds (an instance of the label within 0.3 m).
    let seeable: Vec<_> = scene
        .entities
        .iter()
        .filter(|e| e.waypoint.is_some())
        .filter(|e| {
            !scene.entities.iter().any(|o| {
                !std::ptr::eq(o, *e) && o.label == e.label && (o.position - e.position).norm() < 1.0
            })
        })
        .collect();
    let held = seeable
        .iter()
        .filter(|e| {
            g.instances()
                .any(|i| i.label == e.label && (i.position - e.position).norm() < 0.3)
        })
        .count();
    (sizes, held as f64 / seeable.len() as f64)
}

#[test]
fn forgetting_by_misses_keeps_the_graph_flat_and_the_real_objects_over_a_long_tour() {
    use sarp_world::DetectorRegime;
    let rounds = 600;
    for regime in DetectorRegime::ALL {
        let model = DetectorModel {
            regime,
            ..DetectorModel::default()
        };
        let (sizes, held) = long_tour(&model, FusionConfig::default(), rounds);
        // The graph levels off within about 200 rounds (4,000 images), then stays.
        let levelled = *sizes[100..300].iter().max().unwrap();
        let later = *sizes[300..].iter().max().unwrap();
        let last = *sizes.last().unwrap();
        let peak = *sizes.iter().max().unwrap();
        // Without misses (the seen-once window only) the same tour grows all along.
        let (off, _) = long_tour(
            &model,
            FusionConfig {
                misses: None,
                ..FusionConfig::default()
            },
            rounds,
        );
        let every: Vec<String> = (0..rounds)
            .step_by(100)
            .map(|r| format!("{}: {} ({})", r + 1, sizes[r], off[r]))
            .collect();
        println!(
            "{regime}: instances after rounds (without misses) {}, {rounds}: {last} ({}); peak {peak}; real objects held {held:.3}",
            every.join(", "),
            off.last().unwrap()
        );
        assert!(
            later * 100 <= levelled * 120,
            "{regime}: the graph grew from at most {levelled} (rounds 101-300) to {later} (rounds 301-{rounds})"
        );
        assert!(
            held >= 0.97,
            "{regime}: only {held:.3} of the isolated real objects are still held"
        );
        assert!(
            *off.last().unwrap() >= 5 * last,
            "{regime}: without misses {} instances, with {last}",
            off.last().unwrap()
        );
    }
}
