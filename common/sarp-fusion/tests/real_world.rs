//! Fusion of the simulated detector's images of a real floor plan.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sarp_fusion::{FusionConfig, GlobalGraph};
use sarp_world::{camera_pose, DataDir, DetectorModel, World};
use std::path::PathBuf;

fn world() -> World {
    let p = std::env::var_os("SARP_DATA_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data"));
    World::load(&DataDir::resolve(Some(p)).unwrap()).unwrap()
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
