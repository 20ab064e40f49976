//! The interval math of `stats` on known values, and Table I's summary outputs on hand-built
//! trials (no data needed).

use sarp_eval::stats::{
    failures, mean_ci, paired, paired_clustered, ratio_ci, ratio_ci_clustered, summarise,
    t_quantile, wilson_ci, Failures, Interval, Z_95,
};
use sarp_eval::table1::{row_names, summarise_cells, TrialRecord};
use sarp_eval::trial::Step;
use sarp_eval::{Method, Table1Result, TrialOutcome, TrialSpec};
use sarp_world::RoomType;

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

fn assert_ci(ci: Option<Interval>, lo: f64, hi: f64, tol: f64) {
    let ci = ci.expect("an interval");
    assert!(
        close(ci.lo, lo, tol) && close(ci.hi, hi, tol),
        "{ci:?} vs [{lo}, {hi}]"
    );
}

fn step(detected: Option<bool>, report: bool) -> Step {
    Step {
        robot: 0,
        report,
        waypoint: 1,
        from: 0,
        to: 1,
        cost: if report { 0.0 } else { 1.0 },
        distance_m: 0.0,
        detected,
    }
}

fn outcome(method: Method, cost: f64, success: bool) -> TrialOutcome {
    TrialOutcome {
        method,
        steps: vec![step(Some(success), false), step(None, true)],
        cost,
        distance_m: cost,
        reported: Some(1),
        success,
        hit_step_limit: false,
        biases: Vec::new(),
        first_sight: Default::default(),
        oracle: None,
    }
}

#[test]
fn t_quantiles_match_the_tables() {
    for (df, t) in [
        (1.0, 12.706_204_736),
        (2.0, 4.302_652_730),
        (4.0, 2.776_445_105),
        (9.0, 2.262_157_163),
        (29.0, 2.045_229_642),
        (99.0, 1.984_216_952),
    ] {
        let q = t_quantile(0.975, df);
        assert!(close(q, t, 1e-7), "df {df}: {q} vs {t}");
        assert!(close(t_quantile(0.025, df), -t, 1e-7));
    }
    assert!(close(t_quantile(0.995, 10.0), 3.169_272_673, 1e-7));
    assert_eq!(t_quantile(0.5, 3.0), 0.0);
    // Many degrees of freedom: the normal quantile.
    assert!(close(t_quantile(0.975, 1e6), Z_95, 1e-5));
}

#[test]
fn wilson_intervals_of_known_proportions() {
    let z0 = wilson_ci(0, 10).unwrap();
    assert_eq!(z0.lo, 0.0);
    assert!(close(z0.hi, 0.277_533, 1e-5), "{z0:?}");
    let all = wilson_ci(10, 10).unwrap();
    assert_eq!(all.hi, 1.0);
    assert!(close(all.lo, 0.722_467, 1e-5), "{all:?}");
    assert_ci(wilson_ci(5, 10), 0.236_593, 0.763_407, 1e-5);
    // Symmetric about 1/2 and always inside [0, 1].
    for n in 1..30 {
        for k in 0..=n {
            let a = wilson_ci(k, n).unwrap();
            let b = wilson_ci(n - k, n).unwrap();
            assert!(close(a.lo, 1.0 - b.hi, 1e-12) && close(a.hi, 1.0 - b.lo, 1e-12));
            assert!(0.0 <= a.lo && a.lo <= a.hi && a.hi <= 1.0);
            assert!(a.contains(k as f64 / n as f64));
        }
    }
    assert_eq!(wilson_ci(0, 0), None);
}

#[test]
fn mean_intervals_use_student_t() {
    // mean 3, s = sqrt(2.5), t(0.975, 4) = 2.776445.
    let half = 2.776_445_105 * (2.5f64 / 5.0).sqrt();
    assert_ci(
        mean_ci(&[1.0, 2.0, 3.0, 4.0, 5.0]),
        3.0 - half,
        3.0 + half,
        1e-8,
    );
    let constant = mean_ci(&[7.5; 12]).unwrap();
    assert_eq!(constant, Interval { lo: 7.5, hi: 7.5 });
    assert_eq!(constant.width(), 0.0);
    assert_eq!(mean_ci(&[3.0]), None);
    assert_eq!(mean_ci(&[]), None);
}

#[test]
fn summaries_carry_the_intervals() {
    let outs: Vec<TrialOutcome> = (0..10).map(|i| outcome(Method::Sarp, 4.0, i < 5)).collect();
    let refs: Vec<&TrialOutcome> = outs.iter().collect();
    let s = summarise(&refs);
    assert_eq!(s.cost_ci, Some(Interval { lo: 4.0, hi: 4.0 }));
    assert_eq!(s.success_ci, wilson_ci(5, 10));
    assert_eq!(s.success_rate, 0.5);
    let one = summarise(&refs[..1]);
    assert_eq!(one.cost_ci, None);
    assert!(one.success_ci.is_some());
    assert_eq!(summarise(&[]).success_ci, None);
}

#[test]
fn paired_differences_of_identical_methods_are_exactly_zero() {
    let outs: Vec<TrialOutcome> = [3.0, 5.5, 9.25, 4.0, 12.0, 7.0]
        .iter()
        .enumerate()
        .map(|(i, &c)| outcome(Method::Sarp, c, i % 3 != 0))
        .collect();
    let pairs: Vec<(&TrialOutcome, &TrialOutcome)> = outs.iter().map(|o| (o, o)).collect();
    let p = paired(&pairs);
    let zero = Some(Interval { lo: 0.0, hi: 0.0 });
    assert_eq!(p.trials, 6);
    assert_eq!(p.cost_diff_mean, 0.0);
    assert_eq!(p.cost_diff_ci, zero);
    assert_eq!(p.cost_ratio, Some(1.0));
    assert_eq!(p.cost_ratio_ci, Some(Interval { lo: 1.0, hi: 1.0 }));
    assert_eq!(p.success_diff, 0.0);
    assert_eq!(p.success_diff_ci, zero);
}

#[test]
fn paired_differences_of_known_samples() {
    let m: Vec<TrialOutcome> = [(2.0, true), (4.0, true), (6.0, false), (8.0, true)]
        .iter()
        .map(|&(c, s)| outcome(Method::Sarp, c, s))
        .collect();
    let u: Vec<TrialOutcome> = [(1.0, true), (2.0, false), (3.0, false), (4.0, false)]
        .iter()
        .map(|&(c, s)| outcome(Method::Uniform, c, s))
        .collect();
    let pairs: Vec<(&TrialOutcome, &TrialOutcome)> = m.iter().zip(&u).collect();
    let p = paired(&pairs);
    // Differences 1, 2, 3, 4: mean 2.5, s^2 = 5/3, t(0.975, 3) = 3.182446.
    assert_eq!(p.cost_diff_mean, 2.5);
    let half = 3.182_446_305 * (5.0f64 / 3.0 / 4.0).sqrt();
    assert_ci(p.cost_diff_ci, 2.5 - half, 2.5 + half, 1e-8);
    // Costs exactly proportional: the delta method's variance vanishes.
    assert_eq!(p.cost_ratio, Some(2.0));
    let r = p.cost_ratio_ci.unwrap();
    assert!(close(r.lo, 2.0, 1e-12) && close(r.hi, 2.0, 1e-12), "{r:?}");
    // Success differences 0, 1, 0, 1: mean 0.5, s^2 = 1/3, normal approximation.
    assert_eq!(p.success_diff, 0.5);
    let half = Z_95 * (1.0f64 / 3.0 / 4.0).sqrt();
    assert_ci(p.success_diff_ci, 0.5 - half, 0.5 + half, 1e-12);

    // A ratio with noise: delta method by hand.
    let a = [10.0, 12.0, 9.0, 14.0, 11.0];
    let b = [10.0, 10.0, 11.0, 12.0, 9.0];
    let m: Vec<TrialOutcome> = a.iter().map(|&c| outcome(Method::Sarp, c, true)).collect();
    let u: Vec<TrialOutcome> = b
        .iter()
        .map(|&c| outcome(Method::Uniform, c, true))
        .collect();
    let pairs: Vec<(&TrialOutcome, &TrialOutcome)> = m.iter().zip(&u).collect();
    let p = paired(&pairs);
    let (ma, mb) = (11.2, 10.4);
    let va = a.iter().map(|x| (x - ma) * (x - ma)).sum::<f64>() / 4.0;
    let vb = b.iter().map(|x| (x - mb) * (x - mb)).sum::<f64>() / 4.0;
    let cov = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x - ma) * (y - mb))
        .sum::<f64>()
        / 4.0;
    let r = ma / mb;
    let se = ((va - 2.0 * r * cov + r * r * vb) / (5.0 * mb * mb)).sqrt();
    assert!(close(p.cost_ratio.unwrap(), r, 1e-12));
    assert_ci(p.cost_ratio_ci, r - Z_95 * se, r + Z_95 * se, 1e-12);
    assert_eq!(p.success_diff_ci, Some(Interval { lo: 0.0, hi: 0.0 }));

    // A baseline that costs nothing has no ratio; one pair has no intervals.
    let free = outcome(Method::Uniform, 0.0, true);
    let p = paired(&[(&m[0], &free)]);
    assert_eq!(p.cost_ratio, None);
    assert_eq!(p.cost_ratio_ci, None);
    assert_eq!(p.cost_diff_ci, None);
    assert_eq!(p.success_diff_ci, None);
}

#[test]
fn a_ratio_of_paired_means_is_narrower_than_of_unpaired_ones() {
    // Team rounds move with one robot's on the same trials (a hard trial is hard for both):
    // the pair's covariance narrows the interval of the ratio.
    let one = [4.0, 20.0, 9.0, 30.0, 12.0, 6.0];
    let team = [1.5, 6.0, 3.0, 9.5, 3.5, 2.0];
    let paired_ci = ratio_ci(&team, &one).unwrap();
    let r = team.iter().sum::<f64>() / one.iter().sum::<f64>();
    assert!(paired_ci.contains(r), "{paired_ci:?}");
    // The same samples with the pairing broken (the team's reversed).
    let mut shuffled = team;
    shuffled.reverse();
    let unpaired_ci = ratio_ci(&shuffled, &one).unwrap();
    assert!(unpaired_ci.contains(r));
    assert!(
        paired_ci.width() < 0.5 * unpaired_ci.width(),
        "{paired_ci:?} {unpaired_ci:?}"
    );
    // Nothing to say with fewer than two pairs, unequal lengths or a zero baseline.
    assert_eq!(ratio_ci(&[1.0], &[2.0]), None);
    assert_eq!(ratio_ci(&[1.0, 2.0], &[2.0]), None);
    assert_eq!(ratio_ci(&[1.0, 2.0], &[0.0, 0.0]), None);
}

#[test]
fn trials_of_one_house_widen_the_ratio_interval_together() {
    // Every trial its own cluster: the plain paired interval, to rounding.
    let one = [4.0, 20.0, 9.0, 30.0, 12.0, 6.0, 15.0, 8.0];
    let team = [1.5, 6.0, 3.0, 9.5, 3.5, 2.0, 5.5, 2.0];
    let each: Vec<usize> = (0..8).collect();
    let plain = ratio_ci(&team, &one).unwrap();
    let single = ratio_ci_clustered(&team, &one, &each).unwrap();
    assert!(close(plain.lo, single.lo, 1e-12) && close(plain.hi, single.hi, 1e-12));
    // Two houses where the team did better than its mean ratio in every trial of one and
    // worse in every trial of the other: the residuals add up within a house, and the
    // interval over two houses is wider than the one over eight independent trials.
    let house = [0, 0, 0, 0, 1, 1, 1, 1];
    let team_by_house = [1.0, 5.0, 2.0, 8.0, 4.5, 2.5, 6.0, 3.0];
    let trials = ratio_ci(&team_by_house, &one).unwrap();
    let houses = ratio_ci_clustered(&team_by_house, &one, &house).unwrap();
    assert!(houses.contains(team_by_house.iter().sum::<f64>() / one.iter().sum::<f64>()));
    assert!(houses.width() > trials.width(), "{houses:?} {trials:?}");
    // One house is no sample of houses.
    assert_eq!(ratio_ci_clustered(&team, &one, &[0; 8]), None);
    assert_eq!(ratio_ci_clustered(&team, &one, &[0, 1]), None);
}

#[test]
fn paired_comparisons_clustered_by_house_count_houses_not_trials() {
    // Eight trials in two houses; the method is cheaper than the baseline in one house and
    // dearer in the other, with the success differences likewise split by house.
    let base = [10.0, 12.0, 9.0, 11.0, 10.0, 13.0, 8.0, 12.0];
    let method = [6.0, 7.0, 5.0, 7.0, 12.0, 15.0, 10.0, 14.0];
    let ok = [true, true, true, true, false, true, false, true];
    let m: Vec<TrialOutcome> = method
        .iter()
        .zip(ok)
        .map(|(&c, s)| outcome(Method::Sarp, c, s))
        .collect();
    let u: Vec<TrialOutcome> = base
        .iter()
        .map(|&c| outcome(Method::Uniform, c, true))
        .collect();
    let pairs: Vec<(&TrialOutcome, &TrialOutcome)> = m.iter().zip(&u).collect();
    // Every trial its own cluster: exactly the trial-level comparison.
    let each: Vec<usize> = (0..8).collect();
    let (plain, single) = (paired(&pairs), paired_clustered(&pairs, &each));
    for (a, b) in [
        (plain.cost_diff_ci, single.cost_diff_ci),
        (plain.cost_ratio_ci, single.cost_ratio_ci),
        (plain.success_diff_ci, single.success_diff_ci),
    ] {
        let (a, b) = (a.unwrap(), b.unwrap());
        assert!(
            close(a.lo, b.lo, 1e-12) && close(a.hi, b.hi, 1e-12),
            "{a:?} {b:?}"
        );
    }
    assert_eq!(plain.cost_ratio, single.cost_ratio);
    assert_eq!(plain.cost_diff_mean, single.cost_diff_mean);
    // By house: the same point estimates, and every interval wider, since the trials of a
    // house moved together.
    let house = [0, 0, 0, 0, 1, 1, 1, 1];
    let by_house = paired_clustered(&pairs, &house);
    // Worked out by hand (two houses: t with one degree of freedom for the difference).
    assert_ci(by_house.cost_diff_ci, -40.831_890, 38.581_890, 1e-5);
    assert_ci(by_house.success_diff_ci, -0.739_991, 0.239_991, 1e-5);
    assert_ci(by_house.cost_ratio_ci, 0.315_216, 1.473_019, 1e-5);
    assert_eq!(by_house.cost_ratio, plain.cost_ratio);
    assert_eq!(by_house.success_diff, plain.success_diff);
    for (trials, houses) in [
        (plain.cost_diff_ci, by_house.cost_diff_ci),
        (plain.cost_ratio_ci, by_house.cost_ratio_ci),
        (plain.success_diff_ci, by_house.success_diff_ci),
    ] {
        let (trials, houses) = (trials.unwrap(), houses.unwrap());
        assert!(houses.width() > trials.width(), "{houses:?} {trials:?}");
    }
    // One house is no sample of houses; a cluster list of the wrong length says nothing.
    let one_house = paired_clustered(&pairs, &[0; 8]);
    assert_eq!(one_house.cost_diff_ci, None);
    assert_eq!(one_house.cost_ratio_ci, None);
    assert_eq!(one_house.success_diff_ci, None);
    assert_eq!(paired_clustered(&pairs, &[0, 1]).cost_diff_ci, None);
}

#[test]
fn failures_are_broken_down_by_cause() {
    let never = TrialOutcome {
        steps: vec![
            step(Some(false), false),
            step(Some(false), false),
            step(None, true),
        ],
        ..outcome(Method::Sarp, 2.0, false)
    };
    let after = TrialOutcome {
        steps: vec![
            step(Some(false), false),
            step(Some(true), false),
            step(None, true),
        ],
        ..outcome(Method::Sarp, 2.0, false)
    };
    let limit = TrialOutcome {
        steps: vec![step(Some(true), false), step(Some(false), false)],
        reported: None,
        hit_step_limit: true,
        ..outcome(Method::Sarp, 2.0, false)
    };
    let ok = outcome(Method::Sarp, 2.0, true);
    let outs = [&never, &after, &limit, &ok, &never, &ok];
    assert_eq!(
        failures(&outs),
        Failures {
            trials: 6,
            failures: 4,
            never_detected: 2,
            wrong_after_detection: 1,
            step_limit: 1,
        }
    );
    assert_eq!(failures(&[]), Failures::default());
}

/// Two room types, three trials each, `methods` in order; method `k` costs `k + 1 + trial`
/// and the last method fails its first trial of each room type.
fn table(methods: &[Method]) -> Table1Result {
    let rows = row_names();
    let mut trials = Vec::new();
    for room in [RoomType::Kitchen, RoomType::Bathroom] {
        let room = room.as_str();
        assert!(rows.iter().any(|r| r == room));
        for i in 0..3u64 {
            let outcomes = methods
                .iter()
                .enumerate()
                .map(|(k, &m)| {
                    let fail = k + 1 == methods.len() && i == 0;
                    outcome(m, (k as u64 + 1 + i) as f64, !fail)
                })
                .collect();
            trials.push(TrialRecord {
                room_type: room,
                index: i,
                spec: TrialSpec {
                    floor_plan: format!("{room}-plan"),
                    trial_id: format!("t{i}"),
                    placement: 0,
                    target: "Apple".into(),
                    start: 0,
                    seed: i,
                },
                outcomes,
            });
        }
    }
    let cells = summarise_cells(methods, &trials);
    Table1Result {
        seed: 1,
        floor_plans: vec!["kitchen-plan".into(), "bathroom-plan".into()],
        trials_per_scene: 3,
        methods: methods.to_vec(),
        cells,
        trials,
        solves: 0,
        solve_seconds: 0.0,
    }
}

#[test]
fn table1_keeps_its_csv_and_adds_the_interval_files() {
    let t = table(&[Method::Sarp, Method::Uniform]);
    // table1.csv exactly as before: same header, same columns.
    let csv = t.to_csv();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("method,room_type,trials,cost_mean,cost_std,success_rate,distance_m_mean,step_limit_hits")
    );
    assert_eq!(
        lines.next(),
        Some("sarp,kitchen,3,2.0000,1.0000,1.0000,2.0000,0")
    );

    let ci = t.to_ci_csv();
    let ci_lines: Vec<&str> = ci.lines().collect();
    assert_eq!(
        ci_lines[0],
        "method,room_type,trials,cost_mean,cost_ci_lo,cost_ci_hi,success_rate,success_ci_lo,success_ci_hi"
    );
    assert_eq!(ci_lines.len(), csv.lines().count());
    // Costs 1, 2, 3: mean 2, half-width t(0.975, 2) / sqrt(3).
    let half = 4.302_652_730 / 3f64.sqrt();
    assert!(ci_lines[1].starts_with(&format!(
        "sarp,kitchen,3,2.0000,{:.4},{:.4},1.0000,",
        2.0 - half,
        2.0 + half
    )));
    for (a, b) in ci_lines.iter().zip(csv.lines()).skip(1) {
        let key = |l: &str| l.split(',').take(3).collect::<Vec<_>>().join(",");
        assert_eq!(key(a), key(b));
    }

    let paired_csv = t.to_paired_csv();
    let p: Vec<&str> = paired_csv.lines().collect();
    assert_eq!(
        p[0],
        "method,baseline,room_type,trials,cost_diff_mean,cost_diff_ci_lo,cost_diff_ci_hi,\
         cost_ratio,cost_ratio_ci_lo,cost_ratio_ci_hi,success_diff,success_diff_ci_lo,\
         success_diff_ci_hi"
    );
    // SARP against uniform on kitchen, bathroom, overall; SARP costs 1 less every trial.
    assert_eq!(p.len(), 4);
    assert!(p[1].starts_with("sarp,uniform,kitchen,3,-1.0000,-1.0000,-1.0000,0.6667,"));
    assert!(p[3].starts_with("sarp,uniform,overall,6,-1.0000,"));
    assert!(p[3].contains(",0.3333,"), "{}", p[3]);

    let f = t.to_failures_csv();
    assert_eq!(
        f,
        "method,trials,failures,never_detected,wrong_after_detection,step_limit\n\
         sarp,6,0,0,0,0\n\
         uniform,6,2,2,0,0\n"
    );

    let json = t.to_json();
    let cell = &json["methods"]["sarp"]["overall"];
    assert!(cell["cost_ci"]["lo"].as_f64().unwrap() < 2.5);
    assert!(cell["success_ci"]["hi"].as_f64().unwrap() == 1.0);
    let pj = &json["paired_vs_uniform"]["sarp"]["overall"];
    assert_eq!(pj["trials"], 6);
    assert_eq!(pj["cost_diff_mean"], -1.0);
    assert!(pj["cost_ratio_ci"]["lo"].is_f64());
    assert!(pj["success_diff_ci"]["hi"].is_f64());
    assert!(json["paired_vs_uniform"].get("uniform").is_none());
    assert_eq!(json["failures"]["uniform"]["never_detected"], 2);

    let text = t.to_text();
    assert!(text.contains("paired against the uniform POMDP"), "{text}");
    assert!(text.contains("95% confidence intervals"), "{text}");
    assert!(text.contains("never detected"), "{text}");

    let dir = tempfile::tempdir().unwrap();
    t.write_all(dir.path()).unwrap();
    for (name, body) in [
        ("table1.csv", csv),
        ("table1_ci.csv", ci.clone()),
        ("table1_paired.csv", paired_csv),
        ("table1_failures.csv", f),
    ] {
        assert_eq!(
            std::fs::read_to_string(dir.path().join(name)).unwrap(),
            body
        );
    }
}

#[test]
fn without_the_uniform_pomdp_there_is_nothing_to_pair() {
    let t = table(&[Method::Sarp, Method::Corpp]);
    assert!(t.paired().is_empty());
    assert_eq!(t.to_paired_csv().lines().count(), 1);
    assert_eq!(t.to_json()["paired_vs_uniform"], serde_json::json!({}));
    assert!(!t.to_text().contains("paired against"));
    assert_eq!(t.failures().len(), 2);
}

/// Where a team's rounds go: the first round a robot stood at a location of the target, and
/// the first round one detected it there; later sightings and other locations do not move them.
#[test]
fn first_sight_keeps_the_first_visit_and_the_first_true_detection() {
    use sarp_eval::trial::FirstSight;
    let truth = [4, 7];
    let mut s = FirstSight::default();
    s.see(0, 1, true, &truth);
    assert_eq!(
        s,
        FirstSight::default(),
        "a detection elsewhere is no sighting"
    );
    s.see(1, 4, false, &truth);
    s.see(2, 7, true, &truth);
    s.see(3, 4, true, &truth);
    assert_eq!(
        s,
        FirstSight {
            visit: Some(1),
            detection: Some(2)
        }
    );
}

/// Against the oracle: the ratio of mean costs and the mean SPL over the trials that have an
/// oracle; none without one.
#[test]
fn a_method_is_measured_against_the_oracle() {
    use sarp_eval::oracle::Oracle;
    let with = |cost: f64, success: bool, oracle_cost: f64, oracle_m: f64| TrialOutcome {
        oracle: Some(Oracle {
            cost: oracle_cost,
            distance_m: oracle_m,
        }),
        ..outcome(Method::Sarp, cost, success)
    };
    // distance_m is the cost in `outcome`: SPL = 1/4 and 0 (a failure).
    let outs = [with(4.0, true, 2.0, 1.0), with(8.0, false, 2.0, 1.0)];
    let refs: Vec<&TrialOutcome> = outs.iter().collect();
    let o = sarp_eval::stats::vs_oracle(&refs).unwrap();
    assert_eq!(o.trials, 2);
    assert_eq!(o.oracle_cost_mean, 2.0);
    assert_eq!(o.cost_ratio, 3.0);
    assert_eq!(o.spl_mean, 0.125);
    assert!(o.spl_ci.is_some() && o.cost_ratio_ci.is_some());
    assert_eq!(summarise(&refs).vs_oracle, Some(o));
    let none = outcome(Method::Sarp, 1.0, true);
    assert_eq!(sarp_eval::stats::vs_oracle(&[&none]), None);
}
