//! Placements from another source than ALFRED, against the real layouts and
//! object-types table.

use sarp_world::*;

fn data_dir() -> DataDir {
    DataDir::resolve(Some(sarp_testkit::data_dir())).expect("real data dir")
}

#[test]
fn a_bottle_loads_with_the_table_and_a_spaceship_is_named_or_skipped() {
    let dir = data_dir();
    let layouts = Layouts::load(&dir.layouts()).unwrap();
    let table = ObjectTypes::load_from_dir(&dir).unwrap();
    assert_eq!(table.len(), 125);
    assert!(
        !layouts.labels().iter().any(|l| l == "Bottle"),
        "premise: no plan lists Bottle"
    );
    assert_eq!(table.size_class("Bottle"), Some(SizeClass::Medium));
    let line = |t: &str, ty: &str| {
        format!(
            r#"{{"trial_id":"{t}","floor_plan":"FloorPlan1","object_poses":[{{"objectName":"X_1","objectType":"{ty}","position":{{"x":0.0,"y":0.9,"z":0.0}}}},{{"objectName":"Apple_1","objectType":"Apple","position":{{"x":0.5,"y":0.9,"z":0.0}}}}]}}"#
        )
    };
    let text = format!("{}\n{}\n", line("a", "Bottle"), line("b", "Spaceship"));
    let opts = PlacementOptions {
        object_types: Some(table),
        unknown_types: UnknownTypes::Error,
    };
    let msg = Placements::from_reader_with(text.as_bytes(), "other.jsonl", &layouts, &opts)
        .unwrap_err()
        .to_string();
    assert!(
        msg.starts_with("other.jsonl line 2") && msg.contains("\"Spaceship\""),
        "{msg}"
    );
    let skip = PlacementOptions {
        unknown_types: UnknownTypes::Skip,
        ..opts
    };
    let p = Placements::from_reader_with(text.as_bytes(), "other.jsonl", &layouts, &skip).unwrap();
    assert_eq!((p.len(), p.skipped()), (2, 1));
    let world = World::from_parts(layouts, p);
    let trial = world.trials("FloorPlan1").next().unwrap();
    let scene = world.scene_of(trial).unwrap();
    assert!(scene.labels.iter().any(|l| l == "Bottle"));
    assert!(scene.entities.iter().any(|e| e.label == "Bottle"));
}

#[test]
fn the_alfred_file_loads_identically_with_default_options() {
    let dir = data_dir();
    let layouts = Layouts::load(&dir.layouts()).unwrap();
    let a = Placements::load(&dir.placements(), &layouts).unwrap();
    let b =
        Placements::load_with(&dir.placements(), &layouts, &PlacementOptions::default()).unwrap();
    assert_eq!(a.len(), b.len());
    assert!(a.iter().zip(b.iter()).all(|(x, y)| x == y));
    assert_eq!(b.skipped(), 0);
}
