//! Searches in houses of several rooms on the real data: the building trial's world, the
//! hierarchical plan, the priors across rooms, teams.

use sarp_agent::Coordination;
use sarp_eval::building::{
    house_trials, run_building, run_building_trial, team_starts, BuildingConfig, House, Planning,
    RoomTypeTable,
};
use sarp_eval::{Method, Setup, SetupConfig};
use sarp_sim::{building_world, SimRobot};
use sarp_world::{SearchMap, Split};
use std::path::PathBuf;
use std::sync::OnceLock;

fn data_dir() -> PathBuf {
    sarp_testkit::data_dir()
}

fn setup() -> &'static Setup {
    static S: OnceLock<Setup> = OnceLock::new();
    S.get_or_init(|| {
        Setup::load(SetupConfig {
            data_dir: Some(data_dir()),
            training_trials_per_scene: Some(2),
            ..SetupConfig::default()
        })
        .expect("the real data loads")
    })
}

fn house() -> &'static House {
    static H: OnceLock<House> = OnceLock::new();
    H.get_or_init(|| House::make(&setup().world, 4, 7, Split::Eval).expect("a house"))
}

#[test]
fn a_robot_in_a_house_sees_its_own_room_in_the_building_frame() {
    let (s, h) = (setup(), house());
    let spec = &house_trials(s, h, 1, 3).unwrap()[0];
    let bw = building_world(
        &s.world,
        &h.building,
        &h.map,
        &spec.placements,
        &spec.target,
    )
    .unwrap();
    assert!(!bw.truth.is_empty(), "the target is somewhere");
    assert!(bw.truth.iter().any(|&l| h.room_of(l) == spec.target_room));
    let motion = sarp_sim::Motion {
        p_move: 1.0,
        stay_cost: 10.0,
        move_cost: 10.0,
        unit_distance: 1.0,
    };
    // At every location the image's pose is the location's building position, and the
    // detections are of the objects of that location's room.
    let mut seen_target = false;
    for l in 0..h.len() {
        let scenes = bw.scenes.iter().collect();
        let mut r = SimRobot::in_rooms(
            &s.detector,
            scenes,
            &*h.map,
            "r1",
            &spec.target,
            l,
            1,
            motion,
        )
        .unwrap();
        let g = r.look();
        let p = h.map.position(l);
        let t = g.pose.translation.vector;
        assert!(
            (t.x - p.x).abs() < 1e-9 && (t.z - p.z).abs() < 1e-9,
            "pose at {l}"
        );
        let room = &bw.scenes[h.room_of(l)];
        let (_, offset) = h.map.frame(l);
        for d in &g.detections {
            let at = g.pose * d.centroid_camera;
            // A true detection lies near an object of its label in this room, moved into the
            // building frame (false positives have none).
            let true_one = room
                .entities
                .iter()
                .any(|e| e.label == d.label && ((e.position + offset) - at).norm() < 1.0);
            seen_target |= true_one && d.label == spec.target;
        }
    }
    assert!(seen_target, "some location sees the target");
}

#[test]
fn house_trials_repeat_and_every_method_runs_on_them() {
    let (s, h) = (setup(), house());
    let a = house_trials(s, h, 3, 11).unwrap();
    let b = house_trials(s, h, 3, 11).unwrap();
    assert_eq!(a, b, "a seeded draw repeats");
    let table = RoomTypeTable::from_training(&s.world);
    for m in Method::EVERY {
        let o = run_building_trial(
            s,
            h,
            &table,
            &a[0],
            m,
            &[a[0].start],
            Coordination::Sequential,
            Planning::Hierarchical,
        )
        .unwrap();
        let again = run_building_trial(
            s,
            h,
            &table,
            &a[0],
            m,
            &[a[0].start],
            Coordination::Sequential,
            Planning::Hierarchical,
        )
        .unwrap();
        assert_eq!(o.outcome, again.outcome, "{m:?} is deterministic");
        let cost: f64 = o.outcome.steps.iter().map(|s| s.cost).sum();
        assert!((cost - o.outcome.cost).abs() < 1e-9);
        for st in &o.outcome.steps {
            assert!(st.to < h.len());
        }
    }
}

#[test]
fn the_hierarchical_plan_finds_targets_across_rooms() {
    let (s, h) = (setup(), house());
    let table = RoomTypeTable::from_training(&s.world);
    let trials = house_trials(s, h, 12, 5).unwrap();
    let mut found = 0;
    let mut other_room = 0;
    for spec in &trials {
        let o = run_building_trial(
            s,
            h,
            &table,
            spec,
            Method::Uniform,
            &[spec.start],
            Coordination::Sequential,
            Planning::Hierarchical,
        )
        .unwrap();
        found += usize::from(o.outcome.success);
        let start_room = h.room_of(spec.start);
        if o.outcome.success && o.outcome.reported.map(|l| h.room_of(l)) != Some(start_room) {
            other_room += 1;
        }
    }
    assert!(found >= 8, "found {found} of 12");
    assert!(
        other_room >= 1,
        "no target was found outside the start room"
    );
}

#[test]
fn a_room_type_prior_favours_the_rooms_that_hold_the_type() {
    let (s, h) = (setup(), house());
    let table = RoomTypeTable::from_training(&s.world);
    for (object, room_type) in [("ToiletPaper", "bathroom"), ("Apple", "kitchen")] {
        let p = table.prior(h, &h.room_types(&s.world), object, 0.1);
        assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-9);
        let mut mass = vec![0.0; h.rooms.len()];
        for (l, x) in p.iter().enumerate() {
            mass[h.room_of(l)] += x;
        }
        let room = h
            .building
            .rooms
            .iter()
            .position(|r| r.room_type == room_type)
            .unwrap();
        let top = sarp_agent::belief::argmax(&mass);
        assert_eq!(top, room, "{object}'s room is the {room_type}: {mass:?}");
    }
    // A type never placed gets the uniform belief.
    let u = table.prior(h, &h.room_types(&s.world), "NoSuchType", 0.1);
    assert!(u.iter().all(|x| (x - 1.0 / h.len() as f64).abs() < 1e-12));
}

/// `--hide-room-types`: the methods other than the room-type prior run exactly as with the
/// types (they never read them); the room-type prior reads each room's type off the trial's
/// survey graph, and mostly reads it right.
#[test]
fn with_the_room_types_hidden_only_the_room_type_prior_changes_and_it_reads_them() {
    let s = setup();
    let cfg = BuildingConfig {
        houses: 2,
        trials: 3,
        methods: vec![Method::Uniform, Method::SarpPrior, Method::RoomType],
        ..BuildingConfig::default()
    };
    let shown = run_building(s, &cfg).unwrap();
    let hidden = run_building(
        s,
        &BuildingConfig {
            hide_room_types: true,
            ..cfg.clone()
        },
    )
    .unwrap();
    assert!(shown.room_types_read.is_none());
    for (a, b) in shown.rows.iter().zip(&hidden.rows) {
        assert_eq!(a.method, b.method);
        if a.method != Method::RoomType {
            assert_eq!(a.summary.cost_mean, b.summary.cost_mean, "{:?}", a.method);
            assert_eq!(
                a.summary.success_rate, b.summary.success_rate,
                "{:?}",
                a.method
            );
        }
    }
    let read = hidden.room_types_read.expect("the reading's counts");
    let rooms = cfg.houses * cfg.trials * cfg.rooms;
    assert_eq!(read.right + read.wrong + read.unread, rooms, "{read:?}");
    eprintln!("room types read: {read:?}");
    assert!(read.right * 4 >= rooms * 3, "{read:?}");
}

/// The room types read off part of the survey graph: each instance kept with probability
/// `keep` (seeded), as a fleet that has seen only some of each room. Prints the share read
/// right per `keep`; with half the instances most rooms still read right.
#[test]
fn room_types_read_off_part_of_a_graph() {
    use rand::{Rng, SeedableRng};
    let s = setup();
    let training = sarp_world::split::floor_plans_of(s.world.layouts(), Split::Train);
    let reader = sarp_world::RoomTypeReader::learn(&s.world, training);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2022);
    let mut right = std::collections::BTreeMap::<u32, (usize, usize)>::new();
    for seed in 0..4u64 {
        let h = House::make(&s.world, 4, 2022 + seed, Split::Eval).unwrap();
        let truth = h.room_types(&s.world);
        for spec in house_trials(s, &h, 2, 2022).unwrap() {
            let plan = sarp_eval::building::house_plan(
                s,
                &h,
                &spec.target,
                Planning::Hierarchical,
                spec.start,
            )
            .unwrap();
            let graph = sarp_eval::building::survey_house(
                s,
                &h,
                &spec,
                sarp_sim::Motion::of(plan.params()),
            )
            .unwrap();
            for keep in [100u32, 50, 25, 10] {
                let part: Vec<_> = graph
                    .instances()
                    .filter(|_| rng.gen_range(0..100) < keep)
                    .collect();
                let read = h.read_room_types_of(&reader, part);
                let e = right.entry(keep).or_default();
                e.0 += read
                    .iter()
                    .zip(&truth)
                    .filter(|(a, b)| a.is_some() && a == b)
                    .count();
                e.1 += truth.len();
            }
        }
    }
    eprintln!("rooms read right, by the percentage of the survey graph kept: {right:?}");
    let share = |k: u32| right[&k].0 as f64 / right[&k].1 as f64;
    assert!(share(100) >= 0.75 && share(50) >= 0.5, "{right:?}");
}

#[test]
fn two_robots_in_a_house_spread_over_its_rooms() {
    let (s, h) = (setup(), house());
    let starts = team_starts(0, 2, h.len());
    assert_ne!(h.room_of(starts[0]), h.room_of(starts[1]));
    let table = RoomTypeTable::from_training(&s.world);
    let spec = &house_trials(s, h, 1, 9).unwrap()[0];
    let o = run_building_trial(
        s,
        h,
        &table,
        spec,
        Method::Sarp,
        &starts,
        Coordination::Sequential,
        Planning::Hierarchical,
    )
    .unwrap();
    assert!(o.outcome.steps.iter().any(|st| st.robot == 1));
}

#[test]
fn the_plan_heads_for_the_room_with_the_mass_and_reports_only_what_the_building_supports() {
    use sarp_pomdp::target_search::SearchAction;
    let (s, h) = (setup(), house());
    let plan = sarp_eval::building::house_plan(
        s,
        h,
        "Apple",
        sarp_eval::building::Planning::Hierarchical,
        0,
    )
    .unwrap();
    let n = h.len();
    // Most of the mass on the last location (the last room); the robot in room 0.
    let goal = n - 1;
    let mut b = vec![0.1 / (n - 1) as f64; n];
    b[goal] = 0.9;
    let at = 0;
    match plan.act(&b, at).unwrap() {
        SearchAction::Go(j) => {
            assert!(
                h.map.distance_m(j, goal) < h.map.distance_m(at, goal),
                "{j} is no closer to {goal}"
            );
            assert!(h.map.is_adjacent(at, j));
        }
        a => panic!("expected a move, got {a:?}"),
    }
    // Mass at the robot's own location: a report where it holds 0.9, never below half.
    let mut b = vec![0.1 / (n - 1) as f64; n];
    b[at] = 0.9;
    assert_eq!(plan.act(&b, at).unwrap(), SearchAction::Report(at));
    for p in [0.2, 0.3, 0.45] {
        let mut b = vec![(1.0 - p) / (n - 1) as f64; n];
        b[at] = p;
        assert!(
            !matches!(plan.act(&b, at).unwrap(), SearchAction::Report(_)),
            "reported with {p} of the mass"
        );
    }
    // Malformed beliefs are errors, not panics.
    assert!(plan.act(&b[..n - 1], at).is_err());
    assert!(plan.act(&b, n).is_err());
}
