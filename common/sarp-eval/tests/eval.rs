//! End-to-end checks of the evaluation on the real data (few trials, fast in debug).

use sarp_agent::{predefined_route, step_limit};
use sarp_eval::map::SearchMap;
use sarp_eval::{
    run_h2, run_table1, run_trial, target_search_model_for, H2Config, Method, Setup, SetupConfig,
    Table1Config,
};
use std::path::PathBuf;
use std::sync::OnceLock;

fn sample_trial(
    s: &Setup,
    plan: &str,
    seed: u64,
    i: u64,
) -> Result<sarp_eval::TrialSpec, sarp_sim::SimError> {
    sarp_sim::sample_trial(&s.world, plan, sarp_sim::TrialDraw::default(), seed, i)
}

fn sample_trial_for_target(
    s: &Setup,
    plan: &str,
    target: &str,
    seed: u64,
    i: u64,
) -> Result<sarp_eval::TrialSpec, sarp_sim::SimError> {
    let draw = sarp_sim::TrialDraw {
        target: Some(target),
    };
    sarp_sim::sample_trial(&s.world, plan, draw, seed, i)
}

fn data_dir() -> PathBuf {
    sarp_testkit::data_dir()
}

fn config() -> SetupConfig {
    SetupConfig {
        data_dir: Some(data_dir()),
        training_trials_per_scene: Some(2),
        ..SetupConfig::default()
    }
}

fn setup() -> &'static Setup {
    static S: OnceLock<Setup> = OnceLock::new();
    S.get_or_init(|| Setup::load(config()).expect("the real data loads"))
}

#[test]
fn a_seeded_trial_repeats_exactly() {
    let s = setup();
    for i in 0..2 {
        let spec = sample_trial(s, "FloorPlan3", 7, i).unwrap();
        assert_eq!(spec, sample_trial(s, "FloorPlan3", 7, i).unwrap());
        for m in Method::ALL {
            let a = run_trial(s, &spec, m).unwrap();
            let b = run_trial(s, &spec, m).unwrap();
            assert_eq!(a, b, "{m:?} on {spec:?}");
        }
    }
    assert_ne!(
        sample_trial(s, "FloorPlan3", 7, 0).unwrap().seed,
        sample_trial(s, "FloorPlan3", 7, 1).unwrap().seed
    );
}

#[test]
fn cost_is_the_sum_of_go_costs_and_success_means_the_target_is_there() {
    let s = setup();
    for plan in ["FloorPlan3", "FloorPlan401"] {
        let wps = s.world.waypoints(plan).unwrap();
        let unit = s.unit_distance(wps);
        for i in 0..3 {
            let spec = sample_trial(s, plan, 11, i).unwrap();
            let trial = s.world.trials(plan).nth(spec.placement).unwrap();
            let truth = s.world.scene_of(trial).unwrap().waypoints_of(&spec.target);
            assert!(!truth.is_empty());
            for m in Method::ALL {
                let o = run_trial(s, &spec, m).unwrap();
                assert!(o.steps.len() <= step_limit(wps.len()));
                let mut sum = 0.0;
                for st in &o.steps {
                    let expected = if st.report {
                        0.0
                    } else if st.from == st.waypoint {
                        s.config.look_cost
                    } else {
                        10.0 * wps.distance_m(st.from, st.waypoint) / unit
                    };
                    assert!((st.cost - expected).abs() < 1e-9, "{m:?} step {st:?}");
                    sum += st.cost;
                }
                assert!((o.cost - sum).abs() < 1e-9);
                assert_eq!(o.success, o.reported.is_some_and(|r| truth.contains(&r)));
                assert_eq!(o.hit_step_limit, o.reported.is_none());
                if let Some(last) = o.steps.last() {
                    assert_eq!(last.report, o.reported.is_some());
                    // The paper's terminate reports where the robot stands (the predefined
                    // tour reports its belief's argmax, wherever it is).
                    if last.report && m != Method::Predefined {
                        assert_eq!(last.waypoint, last.from, "{m:?} {last:?}");
                    }
                }
            }
        }
    }
}

#[test]
fn methods_see_identical_trials() {
    // SARP differs from the uniform POMDP only after its first Detected (the bias), so up to
    // and including that step both must have taken the same actions and seen the same
    // outcomes: same policy, same images, same move outcomes.
    let s = setup();
    let mut compared = 0;
    for plan in ["FloorPlan212", "FloorPlan3", "FloorPlan301"] {
        for i in 0..4 {
            let spec = sample_trial(s, plan, 3, i).unwrap();
            let u = run_trial(s, &spec, Method::Uniform).unwrap();
            for m in [Method::Sarp, Method::SarpCarryBias] {
                let o = run_trial(s, &spec, m).unwrap();
                let upto = u
                    .steps
                    .iter()
                    .position(|st| st.detected == Some(true))
                    .map_or(u.steps.len(), |k| k + 1);
                assert_eq!(o.steps[..upto], u.steps[..upto], "{m:?} on {spec:?}");
                compared += upto;
            }
            assert_eq!(u.steps[0].from, spec.start);
        }
    }
    assert!(compared > 20, "{compared}");
}

#[test]
fn the_predefined_route_visits_every_waypoint_by_adjacent_moves() {
    let s = setup();
    for plan in ["FloorPlan3", "FloorPlan212", "FloorPlan301", "FloorPlan401"] {
        let wps = s.world.waypoints(plan).unwrap();
        for start in 0..wps.len() {
            let r = predefined_route(wps, start);
            let mut seen = vec![false; wps.len()];
            seen[start] = true;
            let mut at = start;
            for &w in &r {
                assert!(SearchMap::is_adjacent(wps, at, w), "{plan}: {at} -> {w}");
                seen[w] = true;
                at = w;
            }
            assert!(seen.iter().all(|&x| x), "{plan} from {start}: {r:?}");
        }
    }
}

#[test]
fn table1_does_not_depend_on_the_thread_count() {
    let s = setup();
    let cfg = Table1Config {
        floor_plans: Some(vec!["FloorPlan3".into(), "FloorPlan401".into()]),
        trials_per_scene: 3,
        seed: 5,
        ..Table1Config::default()
    };
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap()
        .install(|| run_table1(s, &cfg, &|_, _| {}).unwrap());
    let two = run_table1(
        s,
        &Table1Config {
            threads: Some(2),
            ..cfg.clone()
        },
        &|_, _| {},
    )
    .unwrap();
    assert_eq!(one.to_csv(), two.to_csv());
    assert_eq!(
        serde_json::to_string(&one.trials).unwrap(),
        serde_json::to_string(&two.trials).unwrap()
    );
    assert_eq!(one.trials.len(), 6);
    let json = one.to_json();
    for m in Method::ALL {
        let cell = &json["methods"][m.as_str()]["overall"];
        assert_eq!(cell["trials"], 6, "{json}");
        assert!(cell["success_rate"].as_f64().unwrap() <= 1.0);
        assert!(json["methods"][m.as_str()]["kitchen"].is_object());
    }
    let dir = tempfile::tempdir().unwrap();
    one.write_all(dir.path()).unwrap();
    for f in [
        "table1.txt",
        "table1.csv",
        "table1.json",
        "table1.svg",
        "table1_trials.jsonl",
    ] {
        assert!(dir.path().join(f).metadata().unwrap().len() > 0, "{f}");
    }
    assert!(one.to_text().contains("overall"));
}

#[test]
fn h2_runs_and_grows_the_baseline_state() {
    let s = setup();
    let h = run_h2(
        s,
        &H2Config {
            max_extra_objects: 1,
            trials: 3,
            seed: 1,
            ..H2Config::default()
        },
        &|_, _| {},
    )
    .unwrap();
    assert_eq!(h.rows.len(), 2);
    assert_eq!(h.rows[0].uniform_states, 3 * 3 + 1);
    assert_eq!(h.rows[1].uniform_states, 27 + 1);
    assert_eq!(h.rows[1].extra_objects.len(), 1);
    assert_eq!(h.rows[0].sarp.trials, 3);
    let dir = tempfile::tempdir().unwrap();
    h.write_all(dir.path()).unwrap();
    assert!(dir.path().join("h2.svg").exists());
}

#[test]
fn bad_inputs_give_clear_errors() {
    let s = setup();
    let e = sample_trial(s, "FloorPlan999", 1, 0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("FloorPlan999"), "{e}");
    let e = sample_trial_for_target(s, "FloorPlan3", "Spaceship", 1, 0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("Spaceship") && e.contains("FloorPlan3"), "{e}");
    let e = target_search_model_for(s, "FloorPlan3", "Spaceship", 0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("Spaceship"), "{e}");
    let e = target_search_model_for(s, "FloorPlanX", "Apple", 0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("FloorPlanX"), "{e}");

    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("placements.jsonl");
    let good = r#"{"trial_id":"t1","floor_plan":"FloorPlan3","object_poses":[]}"#;
    std::fs::write(&p, format!("{good}\n{{\"trial_id\": 3,\n")).unwrap();
    let e = Setup::load(SetupConfig {
        placements: Some(p.clone()),
        ..config()
    })
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("line 2") && e.contains("placements.jsonl"),
        "{e}"
    );
}

#[test]
fn the_export_model_matches_the_agents_model() {
    let s = setup();
    let spec = sample_trial(s, "FloorPlan3", 1, 0).unwrap();
    let (model, text) = target_search_model_for(s, "FloorPlan3", &spec.target, spec.start).unwrap();
    let wps = s.world.waypoints("FloorPlan3").unwrap();
    assert_eq!(model.num_waypoints(), wps.len());
    assert!(text.contains(&spec.target) && text.contains("TPR"));
    let solved = s
        .policy("FloorPlan3", s.quantised_rates(&spec.target), spec.start)
        .unwrap();
    assert_eq!(
        model.pomdp().num_states(),
        solved.model.pomdp().num_states()
    );
    assert_eq!(model.pomdp().rewards(0), solved.model.pomdp().rewards(0));
}

#[test]
fn corpp_prior_is_a_distribution_favouring_compatible_receptacles() {
    let s = setup();
    let plan = s.world.floor_plan("FloorPlan3").unwrap();
    let wps = s.world.waypoints("FloorPlan3").unwrap();
    let b = s.rules.prior("Apple", plan, wps);
    assert!((b.iter().sum::<f64>() - 1.0).abs() < 1e-9);
    let fridge = plan
        .receptacles
        .iter()
        .find(|r| r.object_type == "Fridge")
        .and_then(|r| wps.assign(&r.position))
        .unwrap();
    let min = b.iter().copied().fold(f64::INFINITY, f64::min);
    assert!(b[fridge] > min, "{b:?}");
    let u = s.rules.prior("NoSuchType", plan, wps);
    assert!(u
        .iter()
        .all(|&x| (x - 1.0 / wps.len() as f64).abs() < 1e-12));
}
