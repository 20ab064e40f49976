//! The task's round step on a three-waypoint corridor (0 - 1 - 2), solved with a small budget:
//! detections and context bias, carried bias, lost robots, the step limit, the order within a
//! round, the first look, and the end by a report.

use sarp_agent::{
    build_agent, solve_model, AgentSpec, EndReason, RobotObservation, SolveBudget, Solved, Task,
};
use sarp_pomdp::target_search::{SearchAction, TargetSearchParams, WaypointGraph};
use std::sync::Arc;

fn corridor() -> Arc<Solved> {
    let graph = WaypointGraph::path(3);
    let mut params = TargetSearchParams::new(0.8, 0.1);
    params.observe_robot = true;
    params.p_move = 1.0;
    let budget = SolveBudget {
        max_backups: 300,
        precision: 0.5,
    };
    Arc::new(solve_model(&graph, params, &[], "corridor", &budget).unwrap())
}

fn obs(robot: usize, action: Option<usize>, waypoint: usize, detected: bool) -> RobotObservation {
    RobotObservation {
        robot,
        action,
        waypoint,
        detected,
        cost: if action.is_some() { 10.0 } else { 0.0 },
    }
}

fn task(spec: AgentSpec, starts: &[usize], max_rounds: Option<u32>) -> Task {
    let solved = corridor();
    Task::new(build_agent(spec, 3).unwrap(), solved, starts, max_rounds).unwrap()
}

#[test]
fn a_detection_biases_b_prime_by_lambda_and_leaves_b_bayes_only() {
    let mut t = task(AgentSpec::Sarp { carry_bias: false }, &[0], None);
    let first = [obs(0, None, 0, false)];
    assert!(!t.needs_lambda(&first), "a miss asks for no context");
    let out = t.step(&first, None).unwrap();
    assert_eq!(out.commands.len(), 1);
    assert!(out.end.is_none());
    let round = [obs(0, Some(1), 1, true)];
    assert!(t.needs_lambda(&round));
    let lambda = [0.5, 1.0, 0.5];
    let out = t.step(&round, Some(&lambda)).unwrap();
    assert!(out.biased);
    let (b, bp) = (t.belief().base().to_vec(), t.belief().acting().to_vec());
    // b' = eta * lambda .* b
    let eta: f64 = b.iter().zip(&lambda).map(|(x, l)| x * l).sum();
    for i in 0..3 {
        assert!(
            (bp[i] - b[i] * lambda[i] / eta).abs() < 1e-12,
            "{bp:?} vs {b:?}"
        );
    }
    assert!(
        bp[1] > b[1],
        "the bias moves mass toward the detection site"
    );
    assert_eq!(t.cost(), 10.0);
    assert!(out.end.is_none(), "{out:?}");
    // The next miss resets b' to b (Algorithm 1 as written).
    let round = [obs(0, Some(1), 1, false)];
    let out = t.step(&round, None).unwrap();
    assert!(!out.biased);
    assert_eq!(t.belief().acting(), t.belief().base());
    assert_eq!(t.cost(), 20.0);
}

#[test]
fn carry_bias_makes_the_biased_belief_the_base_of_later_updates() {
    let mut plain = task(AgentSpec::Sarp { carry_bias: false }, &[0], None);
    let mut carry = task(AgentSpec::Sarp { carry_bias: true }, &[0], None);
    let lambda = [0.1, 1.0, 0.1];
    for t in [&mut plain, &mut carry] {
        t.step(&[obs(0, None, 0, false)], None).unwrap();
        t.step(&[obs(0, Some(1), 1, true)], Some(&lambda)).unwrap();
    }
    assert_eq!(carry.belief().base(), carry.belief().acting());
    assert_ne!(plain.belief().base(), plain.belief().acting());
    assert_eq!(plain.belief().acting(), carry.belief().acting());
}

#[test]
fn the_uniform_pomdp_never_asks_for_context() {
    let mut t = task(AgentSpec::Uniform, &[0], None);
    t.step(&[obs(0, None, 0, false)], None).unwrap();
    let round = [obs(0, Some(1), 1, true)];
    assert!(!t.needs_lambda(&round));
    let out = t.step(&round, Some(&[0.0, 1.0, 0.0])).unwrap();
    assert!(
        !out.biased,
        "a lambda offered to the uniform POMDP is ignored"
    );
    let b = t.belief().base();
    let s: f64 = b.iter().sum();
    for (x, y) in t.belief().acting().iter().zip(b) {
        assert!((x - y / s).abs() < 1e-15);
    }
}

#[test]
fn in_a_round_misses_apply_before_detections() {
    // r0 detects at 1, r1 misses at 2: whatever the order they come in, b' ends biased.
    let lambda = [0.2, 1.0, 0.2];
    let mut a = task(AgentSpec::Sarp { carry_bias: false }, &[0, 2], None);
    let mut b = task(AgentSpec::Sarp { carry_bias: false }, &[0, 2], None);
    for t in [&mut a, &mut b] {
        t.step(&[obs(0, None, 0, false), obs(1, None, 2, false)], None)
            .unwrap();
    }
    let detect = obs(0, Some(1), 1, true);
    let miss = obs(1, Some(2), 2, false);
    let out_a = a.step(&[detect, miss], Some(&lambda)).unwrap();
    let out_b = b.step(&[miss, detect], Some(&lambda)).unwrap();
    assert!(out_a.biased && out_b.biased);
    assert_eq!(a.belief(), b.belief());
    assert_ne!(a.belief().acting(), a.belief().base());
    assert_eq!(out_a.commands, out_b.commands);
}

#[test]
fn a_lost_robot_gets_no_commands_and_the_last_one_lost_ends_the_task() {
    let mut t = task(AgentSpec::Uniform, &[0, 2], None);
    t.step(&[obs(0, None, 0, false), obs(1, None, 2, false)], None)
        .unwrap();
    t.lose(1);
    assert_eq!(t.active_robots(), vec![0]);
    // The lost robot's observation is ignored.
    let out = t
        .step(&[obs(0, Some(1), 1, false), obs(1, Some(1), 1, true)], None)
        .unwrap();
    assert!(out.commands.iter().all(|(r, _)| *r == 0), "{out:?}");
    assert_eq!(t.cost(), 10.0, "only robot 0's action is charged");
    t.lose(0);
    let out = t.step(&[], None).unwrap();
    let end = out.end.expect("no robots left ends the task");
    assert_eq!(end.reason, EndReason::NoRobotsLeft);
    assert!(t.is_over());
}

#[test]
fn the_step_limit_ends_the_task_unreported() {
    let mut t = task(AgentSpec::Uniform, &[0], Some(2));
    let mut at = 0;
    let mut last = None;
    for round in 0..=2 {
        let o = obs(0, last, at, false);
        let out = t.step(&[o], None).unwrap();
        if round < 2 {
            assert!(out.end.is_none(), "round {round}: {out:?}");
            let (_, SearchAction::Go(j)) = out.commands[0] else {
                panic!("a report with no detection at all: {out:?}");
            };
            last = Some(j);
            at = j;
        } else {
            let end = out.end.expect("the limit ends the task");
            assert_eq!(end.reason, EndReason::StepLimit);
            assert_eq!(end.reported, None);
            assert_eq!(end.rounds, 2);
            assert!(out.commands.is_empty());
        }
    }
}

#[test]
fn the_predefined_tour_visits_then_reports_the_argmax() {
    let routes = vec![sarp_agent::predefined_route(&Corridor, 0)];
    assert_eq!(routes[0], vec![1, 2]);
    let mut t = task(AgentSpec::Predefined { routes }, &[0], None);
    let out = t.step(&[obs(0, None, 0, false)], None).unwrap();
    assert_eq!(out.commands, vec![(0, SearchAction::Go(1))]);
    let out = t.step(&[obs(0, Some(1), 1, true)], None).unwrap();
    assert_eq!(out.commands, vec![(0, SearchAction::Go(2))]);
    let out = t.step(&[obs(0, Some(2), 2, false)], None).unwrap();
    assert_eq!(out.commands, vec![(0, SearchAction::Report(1))]);
    let end = out.end.unwrap();
    assert_eq!(
        (end.reported, end.reporter, end.reason),
        (Some(1), Some(0), EndReason::Reported)
    );
    assert_eq!(end.rounds, 3);
}

#[test]
fn bad_inputs_are_errors_not_panics() {
    let solved = corridor();
    assert!(Task::new(
        build_agent(AgentSpec::Uniform, 3).unwrap(),
        solved.clone(),
        &[],
        None
    )
    .is_err());
    assert!(Task::new(
        build_agent(AgentSpec::Uniform, 3).unwrap(),
        solved.clone(),
        &[7],
        None
    )
    .is_err());
    assert!(build_agent(AgentSpec::Corpp { prior: vec![1.0] }, 3).is_err());
    let mut t = task(AgentSpec::Sarp { carry_bias: false }, &[0], None);
    assert!(t.step(&[obs(5, None, 0, false)], None).is_err());
    t.step(&[obs(0, None, 0, false)], None).unwrap();
    assert!(
        t.step(&[obs(0, Some(1), 1, true)], Some(&[1.0, 1.0]))
            .is_err(),
        "lambda of the wrong length"
    );
    let mut t = task(AgentSpec::Sarp { carry_bias: false }, &[0], None);
    t.step(&[obs(0, None, 0, false)], None).unwrap();
    assert!(
        t.step(&[obs(0, Some(1), 9, false)], None).is_err(),
        "waypoint outside the map"
    );
}

/// The corridor as a search map (for the predefined route).
struct Corridor;

impl sarp_world::SearchMap for Corridor {
    fn len(&self) -> usize {
        3
    }
    fn position(&self, i: usize) -> nalgebra::Point3<f64> {
        nalgebra::Point3::new(i as f64, 0.0, 0.0)
    }
    fn neighbours(&self, i: usize) -> Vec<usize> {
        match i {
            0 => vec![1],
            1 => vec![0, 2],
            _ => vec![1],
        }
    }
    fn distance_m(&self, i: usize, j: usize) -> f64 {
        (i as f64 - j as f64).abs()
    }
    fn detected_at(&self, _: &sarp_wire::LocalSceneGraph, _: &str, _: usize) -> bool {
        false
    }
}

/// A ring of six waypoints, each adjacent to its two neighbours, solved with a small budget.
fn ring() -> Arc<Solved> {
    let n = 6;
    let names = (0..n).map(|i| format!("l{i}")).collect();
    let neighbours = (0..n).map(|i| vec![(i + n - 1) % n, (i + 1) % n]).collect();
    let distances = (0..n)
        .map(|i| {
            (0..n)
                .map(|j| {
                    let d = (i as i64 - j as i64).unsigned_abs() as usize;
                    d.min(n - d) as f64
                })
                .collect()
        })
        .collect();
    let graph = WaypointGraph::new(names, neighbours, distances).unwrap();
    let mut params = TargetSearchParams::new(0.8, 0.1);
    params.observe_robot = true;
    params.p_move = 1.0;
    let budget = SolveBudget {
        max_backups: 400,
        precision: 0.5,
    };
    Arc::new(solve_model(&graph, params, &[], "ring", &budget).unwrap())
}

#[test]
fn coordinated_robots_never_pick_the_same_waypoint_while_another_holds_a_tenth() {
    // Two robots on one belief (at the same waypoint of a ring, and at different ones), on
    // 300 random beliefs each (a fixed LCG). Without coordination they decide on the same
    // belief, so at one waypoint they always choose alike. With sequential coordination they
    // never choose the same waypoint while another waypoint holds a tenth of the mass: the
    // second decides on the belief after the first's look missed, and is sent elsewhere
    // (`sarp_agent::spread`) if its policy still picks the first's waypoint.
    let solved = ring();
    let mut x: u64 = 12345;
    let mut next = || {
        x = x
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((x >> 33) as f64) / f64::from(1u32 << 31)
    };
    let (mut eligible, mut same_with, mut same_without, mut apart) = (0, 0, 0, 0);
    for round in 0..600 {
        let raw: Vec<f64> = (0..6).map(|_| next().powi(3) + 1e-3).collect();
        let sum: f64 = raw.iter().sum();
        let prior: Vec<f64> = raw.iter().map(|v| v / sum).collect();
        let at = (next() * 6.0) as usize % 6;
        // Half the cases: the robots stand at the same waypoint; else at different ones.
        let other = if round % 2 == 0 {
            at
        } else {
            (at + 1 + (next() * 5.0) as usize % 5) % 6
        };
        let mut picks = Vec::new();
        for c in [
            sarp_agent::Coordination::Sequential,
            sarp_agent::Coordination::None,
        ] {
            let agent = build_agent(
                AgentSpec::Corpp {
                    prior: prior.clone(),
                },
                6,
            )
            .unwrap();
            let mut t = Task::new(agent, solved.clone(), &[at, other], None)
                .unwrap()
                .with_coordination(c);
            picks.push(
                t.step(&[obs(0, None, at, false), obs(1, None, other, false)], None)
                    .unwrap(),
            );
        }
        let (seq, none) = (&picks[0], &picks[1]);
        if seq.end.is_some() || none.end.is_some() {
            continue;
        }
        let SearchAction::Go(j) = seq.commands[0].1 else {
            continue;
        };
        if !(0..6).any(|k| k != j && prior[k] >= 0.1) {
            continue;
        }
        eligible += 1;
        if other != at {
            apart += 1;
        }
        if other == at && none.commands[0].1 == none.commands[1].1 {
            same_without += 1;
        }
        if seq.commands[0].1 == seq.commands[1].1 {
            same_with += 1;
            eprintln!("same pick {j} from {at} and {other} on {prior:?}");
        }
    }
    eprintln!(
        "{eligible} beliefs ({apart} with the robots apart): same choice {same_with} with coordination, {same_without} without (robots together)"
    );
    assert!(
        eligible > 200 && apart > 100,
        "only {eligible} beliefs checked"
    );
    assert_eq!(
        same_without,
        eligible - apart,
        "without coordination robots at one waypoint must agree"
    );
    assert_eq!(same_with, 0, "coordinated robots picked the same waypoint");
}

/// A team starts with one look per robot: with the first look in use, round 0's images update
/// the belief like any later look (a miss lowers the start's mass, a detection raises it and
/// asks for context); skipped, as the paper's loop and Table I have it, round 0 only places
/// the robots.
#[test]
fn the_first_look_updates_the_belief_unless_skipped() {
    use sarp_agent::FirstLook;
    let first = [obs(0, None, 0, false), obs(1, None, 2, true)];
    let mut used = task(AgentSpec::Sarp { carry_bias: false }, &[0, 2], None);
    assert_eq!(used.first_look(), FirstLook::Use, "the default");
    assert!(used.needs_lambda(&first));
    let lambda = [0.5, 0.5, 1.0];
    let out = used.step(&first, Some(&lambda)).unwrap();
    assert!(out.biased);
    let b = used.belief().base();
    assert!(b[0] < b[1] && b[1] < b[2], "{b:?}");
    assert_eq!(used.cost(), 0.0, "a first image costs nothing");

    let mut skipped =
        task(AgentSpec::Sarp { carry_bias: false }, &[0, 2], None).with_first_look(FirstLook::Skip);
    assert!(!skipped.needs_lambda(&first));
    let out = skipped.step(&first, None).unwrap();
    assert!(!out.biased);
    let b = skipped.belief().base();
    assert!(b.iter().all(|&x| (x - 1.0 / 3.0).abs() < 1e-12), "{b:?}");
    assert_eq!("skip".parse::<FirstLook>(), Ok(FirstLook::Skip));
    assert!("never"
        .parse::<FirstLook>()
        .unwrap_err()
        .contains("use or skip"));
}

/// With sequential coordination the most promising robot takes its turn first: of two robots
/// whose policies both want the waypoint holding most of the mass, the one already standing
/// there looks again and the other is sent elsewhere, whatever their task order (in task
/// order the first robot would take the waypoint and the one standing there would be moved).
#[test]
fn the_robot_already_at_the_likeliest_waypoint_keeps_it() {
    let solved = ring();
    let task_of = |prior: &[f64], starts: &[usize], c: sarp_agent::Coordination| {
        let agent = build_agent(
            AgentSpec::Corpp {
                prior: prior.to_vec(),
            },
            6,
        )
        .unwrap();
        let mut t = Task::new(agent, solved.clone(), starts, None)
            .unwrap()
            .with_coordination(c)
            .with_first_look(sarp_agent::FirstLook::Skip);
        let first: Vec<RobotObservation> = starts
            .iter()
            .enumerate()
            .map(|(r, &w)| obs(r, None, w, false))
            .collect();
        t.step(&first, None).unwrap()
    };
    let mut collisions = 0;
    // Most of the mass at l3 (a detection there), the rest spread over the ring.
    for heavy in [0.45, 0.5, 0.55, 0.6, 0.7] {
        let rest = (1.0 - heavy) / 5.0;
        let prior: Vec<f64> = (0..6).map(|i| if i == 3 { heavy } else { rest }).collect();
        for other in [2usize, 4] {
            // What each robot's policy wants alone.
            let alone = |w: usize| task_of(&prior, &[w], sarp_agent::Coordination::None);
            let (there, near) = (alone(3), alone(other));
            if there.end.is_some() || near.end.is_some() {
                continue;
            }
            if there.commands[0].1 != SearchAction::Go(3)
                || near.commands[0].1 != SearchAction::Go(3)
            {
                continue;
            }
            collisions += 1;
            for starts in [[3, other], [other, 3]] {
                let seq = task_of(&prior, &starts, sarp_agent::Coordination::Sequential);
                assert_eq!(seq.end, None);
                let at3 = usize::from(starts[1] == 3);
                assert_eq!(
                    seq.commands[at3],
                    (at3, SearchAction::Go(3)),
                    "the robot at l3 looks again (starts {starts:?}, mass {heavy})"
                );
                assert_ne!(
                    seq.commands[1 - at3].1,
                    SearchAction::Go(3),
                    "the other robot goes elsewhere (starts {starts:?}, mass {heavy})"
                );
            }
        }
    }
    assert!(collisions > 0, "no belief on which both robots want l3");
}
