//! Tests on the real data (`SARP_DATA_DIR` or `<repo>/../shared/data`).

use sarp_world::split::{floor_plans_of, Split};
use sarp_world::*;
use std::sync::OnceLock;

fn data_dir() -> DataDir {
    DataDir::resolve(Some(sarp_testkit::data_dir())).expect("real data dir")
}

fn world() -> &'static World {
    static W: OnceLock<World> = OnceLock::new();
    W.get_or_init(|| World::load(&data_dir()).expect("load world"))
}

#[test]
fn all_floor_plans_and_trials_load() {
    let w = world();
    assert_eq!(w.layouts().len(), 120);
    assert_eq!(w.placements().len(), 8051);
    for p in w.layouts().iter() {
        assert!(w.trials(&p.name).count() > 0, "{} has no trials", p.name);
        assert_eq!(
            split::room_type_of_number(p.number),
            Some(p.room_type),
            "{}",
            p.name
        );
    }
    let err = w.floor_plan("FloorPlan31").unwrap_err().to_string();
    assert!(
        err.contains("FloorPlan1") && err.contains("FloorPlan401"),
        "{err}"
    );
}

#[test]
fn waypoints_cover_every_receptacle_deterministically_on_all_120() {
    let w = world();
    let mut counts = Vec::new();
    for p in w.layouts().iter() {
        let a = w.waypoints(&p.name).unwrap();
        let objects: Vec<_> = w
            .trials(&p.name)
            .flat_map(|t| t.objects.iter().map(|o| o.position))
            .collect();
        assert_eq!(
            a,
            &WaypointMap::select_covering(p, &objects),
            "{}: not deterministic",
            p.name
        );
        assert!(a.unseen_receptacles.is_empty(), "{}", p.name);
        for r in 0..p.receptacles.len() {
            assert!(
                a.sees.iter().any(|s| s.contains(&r)),
                "{}: receptacle {r} unseen",
                p.name
            );
        }
        // The adjacency graph is symmetric and connected; distances are symmetric and finite.
        let n = a.len();
        let mut reached = vec![false; n];
        let mut stack = vec![0];
        reached[0] = true;
        while let Some(i) = stack.pop() {
            for &j in a.neighbours(i) {
                assert!(a.is_adjacent(j, i), "{}: asymmetric {i}-{j}", p.name);
                if !reached[j] {
                    reached[j] = true;
                    stack.push(j);
                }
            }
        }
        assert!(
            reached.iter().all(|&r| r),
            "{}: waypoint graph disconnected",
            p.name
        );
        for i in 0..n {
            for j in 0..n {
                let d = a.distance_m(i, j);
                assert!(
                    d.is_finite() && d == a.distance_m(j, i),
                    "{} {i} {j}",
                    p.name
                );
                assert_eq!(d == 0.0, i == j, "{}: two waypoints on one cell", p.name);
            }
        }
        counts.push(n);
    }
    counts.sort_unstable();
    let (min, med, max) = (
        counts[0],
        counts[counts.len() / 2],
        counts[counts.len() - 1],
    );
    assert!(
        min >= 1 && (3..=12).contains(&med) && max <= 25,
        "{min} {med} {max}"
    );
}

#[test]
fn almost_every_placed_object_is_a_valid_target() {
    let w = world();
    let (mut objects, mut targets) = (0usize, 0usize);
    for t in w.placements().iter().step_by(10) {
        let s = w.scene_of(t).unwrap();
        objects += s
            .entities
            .iter()
            .filter(|e| e.kind == EntityKind::Object)
            .count();
        targets += s.targets().count();
    }
    let frac = targets as f64 / objects as f64;
    // A few objects lie where no reachable point sees them (observed 0.3%).
    assert!(frac > 0.99 && frac < 1.0, "{frac}");
}

/// The support rule against ALFRED's record of where each trial's target was picked from.
#[test]
fn support_rule_agrees_with_alfred() {
    use std::io::BufRead;
    let w = world();
    let file = std::fs::File::open(data_dir().placements()).unwrap();
    let reader = std::io::BufReader::new(flate2::read::GzDecoder::new(file));
    let (mut agree, mut total) = (0usize, 0usize);
    for (line, text) in reader.lines().enumerate() {
        let v: serde_json::Value = serde_json::from_str(&text.unwrap()).unwrap();
        let (Some(rtype), Some(id)) = (
            v["first_pickup"]["receptacle"]["objectType"].as_str(),
            v["first_pickup"]["objectId"].as_str(),
        ) else {
            continue;
        };
        let rp = &v["first_pickup"]["receptacle"]["position"];
        let (rx, rz) = (rp["x"].as_f64().unwrap(), rp["z"].as_f64().unwrap());
        let otype = id.split('|').next().unwrap();
        let trial = w.placements().iter().find(|t| t.line == line + 1).unwrap();
        let plan = w.floor_plan(&trial.floor_plan).unwrap();
        if !plan.receptacles.iter().any(|r| r.object_type == rtype) {
            continue; // ALFRED's receptacle type is not in the layout (SinkBasin, StoveBurner...)
        }
        let scene = w.scene_of(trial).unwrap();
        // The target instance: the object of its type nearest to ALFRED's receptacle.
        let Some(obj) = scene
            .entities
            .iter()
            .enumerate()
            .filter(|(_, e)| e.kind == EntityKind::Object && e.label == otype)
            .min_by(|a, b| {
                let d = |e: &Entity| (e.position.x - rx).hypot(e.position.z - rz);
                d(a.1).total_cmp(&d(b.1))
            })
            .map(|(i, _)| i)
        else {
            continue;
        };
        total += 1;
        let sup = scene.relations.iter().find(|r| r.subject == obj);
        if sup.is_some_and(|r| {
            r.predicate != Predicate::Near && scene.entities[r.object].label == rtype
        }) {
            agree += 1;
        }
    }
    let frac = agree as f64 / total as f64;
    // Observed 4951/6082 = 0.814.
    assert!(total > 6000 && frac > 0.78, "{agree}/{total}");
}

#[test]
fn the_split_holds_out_five_per_room_type() {
    let eval = eval_floor_plans();
    assert_eq!(eval, split::eval_floor_plans(), "deterministic");
    let w = world();
    for rt in RoomType::ALL {
        let n = eval
            .iter()
            .filter(|n| w.floor_plan(n).unwrap().room_type == rt)
            .count();
        assert_eq!(n, 5, "{rt:?}");
    }
    assert_eq!(floor_plans_of(w.layouts(), Split::Train).len(), 100);
    assert_eq!(floor_plans_of(w.layouts(), Split::Eval).len(), 20);
    assert!(floor_plans_of(w.layouts(), Split::Train)
        .iter()
        .all(|p| !eval.contains(&p.name)));
    assert_eq!(split_of("FloorPlan999"), None);
}

#[test]
fn the_dataset_uses_training_floor_plans_only_and_is_deterministic() {
    let w = world();
    let config = DatasetConfig {
        trials_per_scene: Some(2),
        ..DatasetConfig::default()
    };
    let d = build_dataset(w, &config).unwrap();
    assert_eq!(d, build_dataset(w, &config).unwrap());
    let eval = eval_floor_plans();
    assert!(d.iter().all(|img| !eval.contains(&img.scene)));
    let scenes: std::collections::BTreeSet<_> = d.iter().map(|i| i.scene.as_str()).collect();
    assert_eq!(scenes.len(), 100);
    assert!(d.iter().any(|i| i.triplets.iter().any(|t| t.1 == "in")));
    assert!(d.iter().any(|i| i.triplets.iter().any(|t| t.1 == "on")));
    // Every triplet's labels are labels of its image.
    for img in &d {
        for (s, _, o) in &img.triplets {
            assert!(img.labels.contains(s) && img.labels.contains(o));
        }
    }
    let mut buf = Vec::new();
    write_dataset(&d[..3], &mut buf).unwrap();
    let text = String::from_utf8(buf).unwrap();
    let first: serde_json::Value = serde_json::from_str(text.lines().next().unwrap()).unwrap();
    let keys: Vec<_> = first.as_object().unwrap().keys().cloned().collect();
    assert_eq!(keys, ["labels", "scene", "triplets"]);
    assert!(first["triplets"]
        .as_array()
        .unwrap()
        .iter()
        .all(|t| t.as_array().unwrap().len() == 3));
}

#[test]
fn measured_rates_separate_true_from_false_detections() {
    let w = world();
    let plans = floor_plans_of(w.layouts(), Split::Train);
    let model = DetectorModel::default();
    let rates = measure_rates(w, &plans[..20], &model, Some(3), 5).unwrap();
    for label in ["Cabinet", "Apple", "Fridge"] {
        let r = rates[label];
        assert!(r.present > 10, "{label}: {r:?}");
        assert!(r.tpr() > 0.5 && r.tpr() < 1.0, "{label}: {}", r.tpr());
        assert!(r.fpr() < r.tpr(), "{label}");
    }
    // A small object is harder to see than furniture.
    assert!(rates["Fridge"].tpr() > rates["Knife"].tpr());
    assert_eq!(
        rates,
        measure_rates(w, &plans[..20], &model, Some(3), 5).unwrap()
    );
}

#[test]
fn a_bad_placements_file_names_its_line() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("p.jsonl");
    let good = r#"{"trial_id":"a","floor_plan":"FloorPlan1","object_poses":[]}"#;
    std::fs::write(
        &path,
        format!("{good}\n{}\n", good.replace("FloorPlan1", "FloorPlan0")),
    )
    .unwrap();
    let err = World::load_with_placements(&data_dir(), &path)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("line 2") && err.contains("FloorPlan0") && err.contains("FloorPlan201"),
        "{err}"
    );
}

#[test]
fn simulated_images_pass_the_perception_validation() {
    let w = world();
    let labels = w.layouts().labels();
    let trial = w.trials("FloorPlan201").next().unwrap();
    let scene = w.scene_of(trial).unwrap();
    let wps = w.waypoints("FloorPlan201").unwrap();
    let model = DetectorModel::default();
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(2);
    for (k, p) in wps.positions.iter().enumerate() {
        let g = model.observe(&scene, &camera_pose(p, 1.0), "robot-1", k as u64, &mut rng);
        assert!(!g.detections.is_empty());
        let raw = sarp_wire::perception::RawPerception::from_local(&g);
        let back = raw.validate(&labels).unwrap();
        assert_eq!(back.detections.len(), g.detections.len());
        assert_eq!(back.relations, g.relations);
    }
}
