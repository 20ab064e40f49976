//! The SARP target-search model, its H-2 variant, and Algorithm 1's beliefs.
#![allow(clippy::needless_range_loop)] // the checks index several parallel vectors

use sarp_pomdp::belief;
use sarp_pomdp::solver::SolveOptions;
use sarp_pomdp::target_search::{
    ObjectDetector, SearchAction, TargetSearchModel, TargetSearchParams, Termination,
    WaypointGraph, PAPER_LOOK_COST,
};
use sarp_pomdp::{cassandra, SparseVec};

#[test]
fn structure_of_the_model() {
    let g = WaypointGraph::path(4);
    let p = TargetSearchParams::new(0.9, 0.05);
    let m = TargetSearchModel::build(&g, &p).unwrap();
    let pomdp = m.pomdp();
    assert_eq!(pomdp.num_states(), 17);
    assert_eq!(pomdp.num_actions(), 8);
    assert_eq!(
        pomdp.observation_names(),
        ["Detected", "NotDetected", "NotApplicable"]
    );
    assert_eq!(
        pomdp.state_names()[m.state_index(3, &[], 1).unwrap()],
        "t3_r1"
    );
    for a in 0..pomdp.num_actions() {
        for s in 0..pomdp.num_states() {
            let (_, v) = pomdp.transition(a).row(s);
            assert!((v.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            let (_, v) = pomdp.observation(a).row(s);
            assert!((v.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        }
    }
    // The robot only moves to neighbours; the target never moves.
    for j in 0..4 {
        let t = pomdp.transition(m.go(j));
        for s in 0..m.terminal() {
            let from = m.decode_state(s).unwrap();
            let (ix, vs) = t.row(s);
            for (&sp, &p) in ix.iter().zip(vs) {
                let to = m.decode_state(sp as usize).unwrap();
                assert_eq!(to.target, from.target);
                assert!(to.robot == from.robot || g.neighbours[from.robot].contains(&to.robot));
                if to.robot != from.robot {
                    assert_eq!(to.robot, j);
                    assert!((p - 0.95).abs() < 1e-12);
                }
            }
        }
    }
    // Report ends the episode; the terminal state absorbs.
    for j in 0..4 {
        let a = m.report(j);
        assert_eq!(m.decode_action(a), Some(SearchAction::Report(j)));
        for s in 0..pomdp.num_states() {
            assert_eq!(pomdp.transition(a).get(s, m.terminal()), 1.0);
            assert_eq!(pomdp.observation(a).get(s, m.not_applicable()), 1.0);
        }
        assert_eq!(
            pomdp.transition(m.go(j)).get(m.terminal(), m.terminal()),
            1.0
        );
        assert_eq!(pomdp.reward(m.terminal(), a), 0.0);
    }
    // Rewards: correct and wrong reports, distance-proportional moves.
    let s = m.state_index(2, &[], 0).unwrap();
    assert_eq!(pomdp.reward(s, m.report(2)), 100.0);
    assert_eq!(pomdp.reward(s, m.report(1)), -100.0);
    assert_eq!(pomdp.reward(s, m.go(1)), -10.0);
    assert_eq!(pomdp.reward(s, m.go(3)), -30.0);
    assert_eq!(pomdp.reward(s, m.go(0)), -1.0);
    // Detection after arriving: TPR at the target's waypoint, FPR elsewhere.
    let det = m.observation(&[true], 0).unwrap();
    assert_eq!(
        pomdp
            .observation(m.go(2))
            .get(m.state_index(2, &[], 2).unwrap(), det),
        0.9
    );
    assert_eq!(
        pomdp
            .observation(m.go(2))
            .get(m.state_index(1, &[], 2).unwrap(), det),
        0.05
    );
    // Uniform start over the target, robot at the start waypoint.
    assert_eq!(m.target_marginal(pomdp.initial_belief()), vec![0.25; 4]);
    // Export and re-import through the Cassandra format.
    let back = cassandra::parse(&cassandra::to_string(pomdp)).unwrap();
    assert!(&back == pomdp);
}

#[test]
fn beliefs_map_between_target_and_full_state() {
    let m = TargetSearchModel::build(&WaypointGraph::path(3), &TargetSearchParams::new(0.8, 0.1))
        .unwrap();
    let full = m.full_belief(&[0.2, 0.3, 0.5], 1).unwrap();
    assert_eq!(full.nnz(), 3);
    assert_eq!(full.get(m.state_index(2, &[], 1).unwrap()), 0.5);
    assert_eq!(m.target_marginal(&full), vec![0.2, 0.3, 0.5]);
    assert!(m.full_belief(&[0.5, 0.5], 0).is_err());
}

#[test]
fn h2_variant_with_extra_objects() {
    let g = WaypointGraph::path(3);
    let p = TargetSearchParams::new(0.9, 0.1);
    let k0 = TargetSearchModel::build_with_objects(&g, &p, &[]).unwrap();
    assert!(k0.pomdp() == TargetSearchModel::build(&g, &p).unwrap().pomdp());
    let objs = [
        ObjectDetector { tpr: 0.7, fpr: 0.2 },
        ObjectDetector { tpr: 0.6, fpr: 0.3 },
    ];
    let m = TargetSearchModel::build_with_objects(&g, &p, &objs).unwrap();
    let pomdp = m.pomdp();
    assert_eq!(pomdp.num_states(), 3 * 3 * 3 * 3 + 1);
    assert_eq!(pomdp.num_observations(), 9);
    let s = m.state_index(1, &[1, 2], 1).unwrap();
    assert_eq!(pomdp.state_names()[s], "t1_x1_x2_r1");
    assert_eq!(m.decode_state(s).unwrap().objects, vec![1, 2]);
    // Target seen (0.9), object 1 seen (0.7, it is here), object 2 not seen (1 - 0.3).
    let o = m.observation(&[true, true, false], 1).unwrap();
    assert_eq!(pomdp.observation_names()[o], "tD-x1D-x2N");
    assert!((pomdp.observation(m.go(1)).get(s, o) - 0.9 * 0.7 * 0.7).abs() < 1e-12);
    assert_eq!(m.target_detected(o), Some(true));
    let full = m.full_belief(&[0.0, 1.0, 0.0], 0).unwrap();
    assert_eq!(full.nnz(), 9);
    let marg = m.target_marginal(&full);
    assert!(
        marg.iter()
            .zip([0.0, 1.0, 0.0])
            .all(|(a, b)| (a - b).abs() < 1e-12),
        "{marg:?}"
    );
    // The Bayes update works on the joint model.
    let b = belief::update(pomdp, pomdp.initial_belief(), m.go(0), o).unwrap();
    assert!((b.sum() - 1.0).abs() < 1e-12);
}

#[test]
fn two_location_policy_reports_when_the_belief_justifies_it() {
    let g = WaypointGraph::path(2);
    let mut p = TargetSearchParams::new(0.9, 0.1);
    p.discount = 0.95;
    let m = TargetSearchModel::build(&g, &p).unwrap();
    let opts = SolveOptions {
        max_backups: Some(20_000),
        ..SolveOptions::default()
    };
    let (policy, report) = sarp_pomdp::solve(m.pomdp(), &opts).unwrap();
    assert!(report.upper_bound - report.lower_bound < 0.05, "{report:?}");
    let act = |b: &[f64], r: usize| {
        m.decode_action(policy.action(&m.full_belief(b, r).unwrap()).unwrap())
            .unwrap()
    };
    // Uncertain: look, do not guess. Certain enough: report.
    assert!(matches!(act(&[0.5, 0.5], 0), SearchAction::Go(_)));
    assert_eq!(act(&[0.995, 0.005], 0), SearchAction::Report(0));
    assert_eq!(act(&[0.005, 0.995], 0), SearchAction::Report(1));
}

#[test]
fn bayes_update_and_zero_probability_observation() {
    let text = "discount: 0.95 values: reward states: l r actions: listen observations: hl hr never
        T: listen identity O: listen 0.85 0.15 0 0.15 0.85 0 R: * : * : * : * 0";
    let m = cassandra::parse(text).unwrap();
    let b0 = SparseVec::from_dense(&[0.5, 0.5]);
    let b1 = belief::update(&m, &b0, 0, 0).unwrap();
    assert!((b1.get(0) - 0.85).abs() < 1e-12);
    assert!((belief::observation_probability(&m, &b0, 0, 0).unwrap() - 0.5).abs() < 1e-12);
    let e = belief::update(&m, &b0, 0, 2).unwrap_err();
    assert!(e.to_string().contains("'never'"), "{e}");
    assert!(belief::update(&m, &b0, 3, 0).is_err());
}

#[test]
fn observed_robot_variant_and_sweep_seeds() {
    let g = WaypointGraph::path(4);
    let mut p = TargetSearchParams::new(0.85, 0.05);
    p.observe_robot = true;
    let m = TargetSearchModel::build(&g, &p).unwrap();
    let pomdp = m.pomdp();
    assert_eq!(pomdp.num_observations(), 2 * 4 + 1);
    let o = m.observation(&[false], 2).unwrap();
    assert_eq!(pomdp.observation_names()[o], "NotDetected_r2");
    assert_eq!(
        (m.target_detected(o), m.observed_robot(o)),
        (Some(false), Some(2))
    );
    // After go_1 from r0 the observation tells where the robot ended up.
    let b1 = belief::update(
        pomdp,
        pomdp.initial_belief(),
        m.go(1),
        m.observation(&[false], 0).unwrap(),
    )
    .unwrap();
    assert!(b1
        .iter()
        .all(|(s, _)| m.decode_state(s).unwrap().robot == 0));
    // Seeds: the controllers' values are valid lower bounds, so the seeded bound at b0 is at
    // least the best controller value, and never above the upper bound.
    let b0 = pomdp.initial_belief();
    let best_seed = m
        .sweep_controllers()
        .iter()
        .flat_map(|c| c.evaluate(pomdp).unwrap())
        .map(|v| b0.dot(&v))
        .fold(f64::NEG_INFINITY, f64::max);
    let mut plain = sarp_pomdp::solver::Solver::new(pomdp, SolveOptions::default()).unwrap();
    let mut seeded = m.solver(SolveOptions::default()).unwrap();
    let (l0, _) = plain.bounds();
    let (l1, u1) = seeded.bounds();
    assert!(best_seed > l0, "sweep {best_seed} vs blind {l0}");
    assert!((l1 - best_seed).abs() < 1e-9 && l1 <= u1);
    let (_, r) = m
        .solve(&SolveOptions {
            max_backups: Some(3000),
            ..SolveOptions::default()
        })
        .unwrap();
    assert!(
        r.lower_bound >= best_seed - 1e-9 && r.lower_bound <= r.upper_bound + 1e-9,
        "{r:?}"
    );
    // A controller that does not fit the model is refused.
    let mut bad = m.sweep_controllers().remove(0);
    bad.actions[0] = 99;
    assert!(bad.evaluate(pomdp).is_err());
}

/// A belief certain of the target must get "report j" even when the solver never sampled
/// one (small budget, many waypoints): the blind "report j now" vectors are exact values and
/// are kept through witness pruning.
#[test]
fn certain_beliefs_report_after_a_small_budget() {
    let g = WaypointGraph::path(8);
    let p = TargetSearchParams::new(0.85, 0.05);
    let m = TargetSearchModel::build(&g, &p).unwrap();
    for budget in [200, 3_000] {
        let (policy, _) = m
            .solve(&SolveOptions {
                max_backups: Some(budget),
                ..SolveOptions::default()
            })
            .unwrap();
        for j in 0..8 {
            let mut b = vec![0.0; 8];
            b[j] = 1.0;
            for r in 0..8 {
                let a = policy.action(&m.full_belief(&b, r).unwrap()).unwrap();
                assert_eq!(
                    m.decode_action(a),
                    Some(SearchAction::Report(j)),
                    "budget {budget}: target certainly at {j}, robot at {r}"
                );
            }
        }
    }
}

fn here_params(tpr: f64, fpr: f64) -> TargetSearchParams {
    TargetSearchParams {
        termination: Termination::Here,
        ..TargetSearchParams::new(tpr, fpr)
    }
}

#[test]
fn termination_defaults_to_anywhere_and_names_parse() {
    let p = TargetSearchParams::new(0.9, 0.05);
    assert_eq!(p.termination, Termination::Anywhere);
    assert_eq!(p.stay_cost, 1.0);
    for t in Termination::ALL {
        assert_eq!(t.as_str().parse::<Termination>().unwrap(), t);
    }
    assert!("there".parse::<Termination>().is_err());
    // Old parameter files (without the field) still read, as Anywhere.
    let mut v = serde_json::to_value(&p).unwrap();
    v.as_object_mut().unwrap().remove("termination");
    let back: TargetSearchParams = serde_json::from_value(v).unwrap();
    assert_eq!(back, p);
    let here: TargetSearchParams =
        serde_json::from_str(&serde_json::to_string(&here_params(0.9, 0.05)).unwrap()).unwrap();
    assert_eq!(here.termination, Termination::Here);
}

#[test]
fn the_papers_terminate_reports_the_robots_own_waypoint() {
    let g = WaypointGraph::path(4);
    let p = TargetSearchParams {
        stay_cost: PAPER_LOOK_COST,
        ..here_params(0.9, 0.05)
    };
    let m = TargetSearchModel::build(&g, &p).unwrap();
    let pomdp = m.pomdp();
    // go_0..go_3 and one terminate; every row of T and O sums to 1 (Pomdp::new checks it to
    // 1e-9; checked again here).
    assert_eq!(pomdp.num_actions(), 5);
    assert_eq!(pomdp.action_names()[4], "terminate");
    assert_eq!(m.terminate(), Some(4));
    for a in 0..pomdp.num_actions() {
        for s in 0..pomdp.num_states() {
            let (_, t) = pomdp.transition(a).row(s);
            assert!((t.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            let (_, o) = pomdp.observation(a).row(s);
            assert!((o.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        }
    }
    let t = m.terminate().unwrap();
    for e in 0..4 {
        for r in 0..4 {
            let s = m.state_index(e, &[], r).unwrap();
            let want = if e == r { 100.0 } else { -100.0 };
            assert_eq!(pomdp.reward(s, t), want, "target {e} robot {r}");
            assert_eq!(pomdp.transition(t).get(s, m.terminal()), 1.0);
            assert_eq!(pomdp.observation(t).get(s, m.not_applicable()), 1.0);
        }
    }
    assert_eq!(pomdp.reward(m.terminal(), t), 0.0);
    // Looking again costs the paper's -10 here; moves as before.
    let s = m.state_index(2, &[], 0).unwrap();
    assert_eq!(pomdp.reward(s, m.go(0)), -10.0);
    assert_eq!(pomdp.reward(s, m.go(1)), -10.0);
    // Decoding: terminate is a report of the robot's waypoint.
    assert_eq!(m.report(3), t);
    assert_eq!(m.decode_action_at(t, 2), Some(SearchAction::Report(2)));
    assert_eq!(m.decode_action_at(1, 2), Some(SearchAction::Go(1)));
    assert_eq!(m.decode_action(t), None);
    assert_eq!(m.decode_action_at(5, 2), None);
    // Anywhere keeps today's indices, with or without the robot.
    let any = TargetSearchModel::build(&g, &TargetSearchParams::new(0.9, 0.05)).unwrap();
    assert_eq!(any.terminate(), None);
    assert_eq!(
        any.decode_action_at(any.report(3), 0),
        Some(SearchAction::Report(3))
    );
    assert_eq!(
        any.decode_action(any.report(3)),
        Some(SearchAction::Report(3))
    );
}

#[test]
fn both_terminations_round_trip_through_the_cassandra_format() {
    let g = WaypointGraph::path(3);
    for termination in Termination::ALL {
        let p = TargetSearchParams {
            termination,
            ..TargetSearchParams::new(0.8, 0.1)
        };
        let m = TargetSearchModel::build(&g, &p).unwrap();
        let text = cassandra::to_string(m.pomdp());
        let back = cassandra::parse(&text).unwrap();
        assert!(&back == m.pomdp(), "{termination}");
        assert_eq!(
            text.contains("terminate"),
            termination == Termination::Here,
            "{termination}"
        );
        // And the H-2 variant.
        let m =
            TargetSearchModel::build_with_objects(&g, &p, &[ObjectDetector { tpr: 0.7, fpr: 0.1 }])
                .unwrap();
        let back = cassandra::parse(&cassandra::to_string(m.pomdp())).unwrap();
        assert!(&back == m.pomdp(), "{termination} with an object");
    }
}

#[test]
fn a_here_policy_walks_to_the_likely_waypoint_before_terminating() {
    let g = WaypointGraph::path(2);
    let mut p = here_params(0.9, 0.1);
    p.discount = 0.95;
    let m = TargetSearchModel::build(&g, &p).unwrap();
    let opts = SolveOptions {
        max_backups: Some(20_000),
        ..SolveOptions::default()
    };
    let (policy, _) = m.solve(&opts).unwrap();
    let act = |b: &[f64], r: usize| {
        m.decode_action_at(policy.action(&m.full_belief(b, r).unwrap()).unwrap(), r)
            .unwrap()
    };
    // Sure it is here: terminate, reporting where the robot stands.
    assert_eq!(act(&[0.995, 0.005], 0), SearchAction::Report(0));
    // Sure it is at the other waypoint: go there first; no report from afar.
    assert_eq!(act(&[0.005, 0.995], 0), SearchAction::Go(1));
    assert_eq!(act(&[0.005, 0.995], 1), SearchAction::Report(1));
}
