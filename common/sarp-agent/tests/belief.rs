//! Algorithm 1's two beliefs on small target-search models: the bias bookkeeping with and
//! without `carry_bias`, bad inputs, and an episode that looks until the belief justifies the
//! report.

#![allow(clippy::needless_range_loop)] // the expected values are written per index, as in the paper

use sarp_agent::belief::{Belief, Bias};
use sarp_pomdp::target_search::{
    SearchAction, TargetSearchModel, TargetSearchParams, WaypointGraph,
};
use sarp_pomdp::SolveOptions;

#[test]
fn algorithm_1_bias_bookkeeping() {
    let g = WaypointGraph::path(3);
    let m = TargetSearchModel::build(&g, &TargetSearchParams::new(0.8, 0.2)).unwrap();
    let lambda = [0.6, 0.3, 0.1];
    for carry in [false, true] {
        let mut sb = Belief::uniform(3, carry);
        // Go to 1 and detect: b = Bayes, b' = eta * lambda .* b.
        sb.update(&m, 1, 1, true, Bias::Lambda(&lambda)).unwrap();
        let b = sb.base().to_vec();
        let expect_b = [0.2 / 1.2, 0.8 / 1.2, 0.2 / 1.2];
        let eta: f64 = (0..3).map(|i| lambda[i] * expect_b[i]).sum();
        let expect_biased: Vec<f64> = (0..3).map(|i| lambda[i] * expect_b[i] / eta).collect();
        for i in 0..3 {
            assert!((sb.acting()[i] - expect_biased[i]).abs() < 1e-12);
            let want = if carry { expect_biased[i] } else { expect_b[i] };
            assert!((b[i] - want).abs() < 1e-12, "carry {carry}");
        }
        // NotDetected: b' = b (the bias is dropped unless it was carried into b).
        sb.update(&m, 2, 2, false, Bias::None).unwrap();
        assert_eq!(sb.acting(), sb.base());
        let prev: Vec<f64> = if carry {
            expect_biased.clone()
        } else {
            expect_b.to_vec()
        };
        let un: Vec<f64> = (0..3)
            .map(|i| prev[i] * if i == 2 { 0.2 } else { 0.8 })
            .collect();
        let z: f64 = un.iter().sum();
        for i in 0..3 {
            assert!((sb.base()[i] - un[i] / z).abs() < 1e-12);
        }
    }
    let mut sb = Belief::uniform(3, false);
    assert!(sb
        .update(&m, 1, 1, true, Bias::Lambda(&[0.0, 0.0, 0.0]))
        .is_err());
    assert!(sb
        .update(&m, 1, 1, true, Bias::Lambda(&[0.5, 0.5]))
        .is_err());
    assert!(sb.update(&m, 1, 7, false, Bias::None).is_err());
    assert!(sb
        .update(&m, 1, 1, true, Bias::Lambda(&[f64::NAN, 1.0, 1.0]))
        .is_err());
}

#[test]
fn an_episode_looks_until_the_belief_justifies_the_report() {
    let g = WaypointGraph::path(2);
    let mut p = TargetSearchParams::new(0.9, 0.1);
    p.discount = 0.95;
    let m = TargetSearchModel::build(&g, &p).unwrap();
    let opts = SolveOptions {
        max_backups: Some(20_000),
        ..SolveOptions::default()
    };
    let (policy, _) = sarp_pomdp::solve(m.pomdp(), &opts).unwrap();
    // The target at 0 and a perfect run of detections: the robot looks until the belief
    // crosses the policy's threshold, then reports location 0 at once.
    let mut sb = Belief::uniform(2, false);
    let mut at = 0;
    let mut steps = 0;
    loop {
        let a = policy
            .action(&m.full_belief(sb.acting(), at).unwrap())
            .unwrap();
        match m.decode_action(a).unwrap() {
            SearchAction::Report(j) => {
                assert_eq!(j, 0);
                assert!(sb.acting()[0] > 0.9, "{:?}", sb.acting());
                break;
            }
            SearchAction::Go(j) => {
                let seen = j == 0;
                let bias = if seen {
                    Bias::Lambda(&[1.0, 1.0])
                } else {
                    Bias::None
                };
                sb.update(&m, j, j, seen, bias).unwrap();
                at = j;
                steps += 1;
                assert!(steps < 10, "never reported: {:?}", sb.acting());
            }
        }
    }
}
