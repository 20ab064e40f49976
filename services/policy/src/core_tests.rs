//! The policy's core without Zenoh: a three-waypoint corridor (0 - 1 - 2) solved with a small
//! budget, tasks driven by hand with the time given.

use super::*;
use crate::journal::Header;
use nalgebra::{Isometry3, Point3};
use sarp_agent::{solve_model, SolveBudget};
use sarp_pomdp::target_search::{TargetSearchParams, WaypointGraph};
use sarp_wire::{Action, TargetObservation};
use std::sync::Arc;

fn corridor() -> TaskMap {
    let graph = WaypointGraph::path(3);
    let mut params = TargetSearchParams::new(0.8, 0.1);
    params.observe_robot = true;
    params.p_move = 1.0;
    let budget = SolveBudget {
        max_backups: 300,
        precision: 0.5,
    };
    let solved = solve_model(&graph, params, &[], "corridor", &budget).unwrap();
    TaskMap {
        plan: Arc::new(solved),
        positions: (0..3).map(|i| Point3::new(i as f64, 0.0, 0.0)).collect(),
        routes: Box::new(|s| (0..3).filter(|&j| j != s).collect()),
    }
}

fn keys() -> Keys {
    Keys::new("test").unwrap()
}

fn settings() -> PolicySettings {
    PolicySettings::default()
}

fn spec(id: &str, robots: &[&str]) -> TaskSpec {
    TaskSpec {
        task_id: id.into(),
        scene: "corridor".into(),
        target: "Mug".into(),
        robots: robots.iter().map(|r| r.to_string()).collect(),
        start_waypoints: (0..robots.len() as u32).collect(),
        seed: 1,
    }
}

fn obs(task: &str, robot: &str, step: u32, at: u32, detected: bool) -> Observation {
    Observation {
        task_id: task.into(),
        robot_id: robot.into(),
        step,
        action: (step > 0).then_some(Action::Go(at)),
        observation: if detected {
            TargetObservation::Detected
        } else {
            TargetObservation::NotDetected
        },
        waypoint: at,
        pose: Isometry3::identity(),
        cost: if step > 0 { 1.0 } else { 0.0 },
        local_graph_seq: Some(u64::from(step)),
    }
}

fn t(ms: u64) -> Now {
    Duration::from_millis(ms)
}

fn commands(out: &[Output]) -> Vec<Command> {
    out.iter()
        .filter_map(|o| match o {
            Output::Command(c) => Some(c.clone()),
            _ => None,
        })
        .collect()
}

fn count(out: &[Output], name: &str) -> f64 {
    out.iter()
        .map(|o| match o {
            Output::Note(Note::Count { name: n, by }) if *n == name => *by,
            _ => 0.0,
        })
        .sum()
}

fn ends(out: &[Output]) -> Vec<TaskOutcome> {
    out.iter()
        .filter_map(|o| match o {
            Output::Task(TaskEvent::Ended(e)) => Some(e.clone()),
            _ => None,
        })
        .collect()
}

/// The journal lines among `out`, in order.
fn journal_ops(out: &[Output]) -> impl Iterator<Item = &JournalOp> {
    out.iter().filter_map(|o| match o {
        Output::Journal { op, .. } => Some(op),
        _ => None,
    })
}

fn lost(out: &[Output]) -> Vec<String> {
    out.iter()
        .filter_map(|o| match o {
            Output::Task(TaskEvent::RobotLost { robot_id, .. }) => Some(robot_id.clone()),
            _ => None,
        })
        .collect()
}

fn requests(out: &[Output]) -> Vec<LikelihoodRequest> {
    out.iter()
        .filter_map(|o| match o {
            Output::Request(r) => Some(r.clone()),
            _ => None,
        })
        .collect()
}

/// A core with one task assigned and planned.
fn started(settings: PolicySettings, robots: &[&str]) -> PolicyCore {
    let mut core = PolicyCore::new(settings, keys()).unwrap();
    let out = core.on_task_event(t(0), TaskEvent::Assigned(spec("t1", robots)));
    assert!(
        matches!(&out[..], [Output::Solve(r)] if r.task_id == "t1"),
        "{out:?}"
    );
    let out = core.on_planned(t(10), "t1", Ok(corridor()));
    assert!(
        commands(&out).is_empty(),
        "no command before the first look: {out:?}"
    );
    core
}

#[test]
fn the_first_look_of_every_robot_gives_the_first_commands() {
    let mut core = started(settings(), &["r1", "r2"]);
    let out = core.on_observation(t(20), obs("t1", "r1", 0, 0, false));
    assert!(commands(&out).is_empty(), "r2 has not looked yet");
    let out = core.on_observation(t(30), obs("t1", "r2", 0, 1, false));
    let cmds = commands(&out);
    assert_eq!(cmds.len(), 2, "{out:?}");
    assert!(cmds.iter().all(|c| c.step == 1 && c.task_id == "t1"));
}

#[test]
fn observations_before_the_assignment_wait_for_it() {
    let mut core = PolicyCore::new(settings(), keys()).unwrap();
    assert!(core
        .on_observation(t(0), obs("t1", "r1", 0, 0, false))
        .is_empty());
    let out = core.on_task_event(t(5), TaskEvent::Assigned(spec("t1", &["r1"])));
    assert!(matches!(&out[..], [Output::Solve(_)]), "{out:?}");
    let out = core.on_planned(t(10), "t1", Ok(corridor()));
    assert_eq!(
        commands(&out).len(),
        1,
        "the early observation was the first look: {out:?}"
    );
}

#[test]
fn an_assignment_starts_its_task_once_and_after_its_end_is_answered_with_the_end() {
    let mut core = started(settings(), &["r1"]);
    let again = core.on_task_event(t(15), TaskEvent::Assigned(spec("t1", &["r1"])));
    assert_eq!(count(&again, "assignments_repeated"), 1.0);
    assert!(
        !again.iter().any(|o| matches!(o, Output::Solve(_))),
        "{again:?}"
    );
    // The robot never looks: its round's time runs out, it is lost and the task ends.
    let deadline = t(10 + settings().observation_timeout_ms);
    let out = core.on_timer(deadline);
    assert_eq!(lost(&out), ["r1"]);
    let end = ends(&out);
    assert_eq!(end.len(), 1, "{out:?}");
    assert_eq!(core.running().count(), 0);
    let again = core.on_task_event(deadline, TaskEvent::Assigned(spec("t1", &["r1"])));
    assert_eq!(ends(&again), end, "the end is said again");
    assert_eq!(count(&again, "ends_resent"), 1.0);
    // Its own end coming back on the tasks key changes nothing.
    assert!(core
        .on_task_event(deadline, TaskEvent::Ended(end[0].clone()))
        .is_empty());
    let late = core.on_observation(deadline, obs("t1", "r1", 1, 1, false));
    assert_eq!(count(&late, "late_observations"), 1.0);
}

#[test]
fn a_late_observation_is_asked_for_again_by_resending_the_command() {
    let mut core = started(settings(), &["r1"]);
    let out = core.on_observation(t(20), obs("t1", "r1", 0, 0, false));
    let first = commands(&out);
    assert_eq!(first.len(), 1);
    let resend = t(20 + settings().command_resend_ms);
    assert_eq!(core.next_deadline(), Some(resend));
    assert!(core.on_timer(resend - t(1)).is_empty(), "nothing due yet");
    let out = core.on_timer(resend);
    assert_eq!(commands(&out), first, "the same command again");
    assert_eq!(count(&out, "commands_resent"), 1.0);
    assert_eq!(
        core.next_deadline(),
        Some(resend + t(settings().command_resend_ms))
    );
}

#[test]
fn a_robot_whose_token_goes_is_lost_only_after_the_grace() {
    let mut core = started(settings(), &["r1", "r2"]);
    let grace = settings().robot_lost_grace_ms;
    assert!(core.on_liveliness(t(100), "r2", false).is_empty());
    let back = core.on_liveliness(t(200), "r2", true);
    assert_eq!(count(&back, "robots_returned"), 1.0);
    assert!(
        lost(&core.on_timer(t(100 + grace))).is_empty(),
        "it came back"
    );
    core.on_liveliness(t(300), "r2", false);
    let out = core.on_timer(t(300 + grace));
    assert_eq!(lost(&out), ["r2"]);
    // The round goes on with r1 alone.
    let out = core.on_observation(t(400), obs("t1", "r1", 0, 0, false));
    assert_eq!(commands(&out).len(), 1, "{out:?}");
    // A robot of no running task leaving is no news.
    assert!(core.on_liveliness(t(500), "r9", false).is_empty());
    assert!(!core.missing.contains_key("r9"));
}

#[test]
fn a_detection_asks_inference_and_steps_on_its_answer_or_without_it() {
    let mut core = started(settings(), &["r1"]);
    let out = core.on_observation(t(20), obs("t1", "r1", 0, 0, false));
    let go = commands(&out)[0].clone();
    let Action::Go(j) = go.action else {
        panic!("a go first: {go:?}")
    };
    let detected = obs("t1", "r1", 1, j, true);
    let out = core.on_observation(t(30), detected);
    let req = requests(&out);
    assert_eq!(req.len(), 1, "{out:?}");
    assert_eq!(req[0].request_id, 1);
    assert!(commands(&out).is_empty(), "the step waits for lambda");
    // Another request's answer is not this round's.
    let reply = |request_id, lambda: Vec<f64>| LikelihoodReply {
        task_id: "t1".into(),
        request_id,
        graph_version: 0,
        lambda,
        converged: true,
        iterations: 1,
    };
    assert!(core.on_reply(t(40), reply(7, vec![1.0; 3])).is_empty());
    let out = core.on_reply(t(50), reply(1, vec![0.2, 0.9, 0.2]));
    assert_eq!(commands(&out).len().max(ends(&out).len()), 1, "{out:?}");
    assert!(commands(&out).iter().all(|c| c.biased));

    // Without an answer, the round is stepped unbiased when the wait is over.
    let mut core = started(settings(), &["r1"]);
    core.on_observation(t(20), obs("t1", "r1", 0, 0, false));
    core.on_observation(t(30), obs("t1", "r1", 1, j, true));
    let s = settings();
    let over = t(30 + s.likelihood_timeout_ms + s.fusion_timeout_ms);
    assert_eq!(core.next_deadline(), Some(over));
    let out = core.on_timer(over);
    assert_eq!(count(&out, "likelihood_timeouts"), 1.0);
    assert!(commands(&out).iter().all(|c| !c.biased), "{out:?}");
}

#[test]
fn an_answer_of_the_wrong_size_is_rejected_and_the_round_goes_on_unbiased() {
    let mut core = started(settings(), &["r1"]);
    let out = core.on_observation(t(20), obs("t1", "r1", 0, 0, false));
    let Action::Go(j) = commands(&out)[0].action else {
        panic!("a go first")
    };
    core.on_observation(t(30), obs("t1", "r1", 1, j, true));
    let out = core.on_reply(
        t(40),
        LikelihoodReply {
            task_id: "t1".into(),
            request_id: 1,
            graph_version: 0,
            lambda: vec![1.0; 5],
            converged: true,
            iterations: 1,
        },
    );
    assert!(
        out.iter()
            .any(|o| matches!(o, Output::Note(Note::Reject { .. }))),
        "{out:?}"
    );
    assert!(commands(&out).iter().all(|c| !c.biased));
}

#[test]
fn observations_are_checked_against_the_running_tasks() {
    let mut core = started(settings(), &["r1"]);
    assert!(matches!(
        core.check_observation(&obs("t1", "r7", 0, 0, false)),
        Err(Rejection::UnknownRobot(r)) if r == "r7"
    ));
    assert!(core
        .check_observation(&obs("t1", "r1", 0, 0, false))
        .is_ok());
    for _ in 0..EARLY_OBSERVATIONS_KEPT {
        core.on_observation(t(1), obs("t2", "r1", 0, 0, false));
    }
    assert!(matches!(
        core.check_observation(&obs("t2", "r1", 0, 0, false)),
        Err(Rejection::Overloaded(_))
    ));
    // An observation that cannot be true takes its robot out of the task.
    let mut bad = obs("t1", "r1", 0, 9, false);
    bad.waypoint = 9;
    let out = core.on_observation(t(2), bad);
    assert_eq!(lost(&out), ["r1"]);
    assert!(out
        .iter()
        .any(|o| matches!(o, Output::Note(Note::Reject { .. }))));
}

#[test]
fn a_bad_assignment_and_a_failed_solve_end_the_task_as_failed() {
    let mut core = PolicyCore::new(settings(), keys()).unwrap();
    let mut s = spec("t1", &["r1"]);
    s.start_waypoints.clear();
    let out = core.on_task_event(t(0), TaskEvent::Assigned(s));
    assert!(ends(&out)[0].reason.starts_with("failed: "), "{out:?}");
    core.on_task_event(t(0), TaskEvent::Assigned(spec("t2", &["r1"])));
    let err = PolicyError::Method("corpp".into());
    let out = core.on_planned(t(1), "t2", Err(err));
    assert!(ends(&out)[0].reason.starts_with("failed: "), "{out:?}");
    assert_eq!(core.running().count(), 0);
}

/// Runs t1 with one robot that always misses, round after round, and returns every output.
fn run_misses(core: &mut PolicyCore, rounds: usize) -> Vec<Output> {
    let mut all = Vec::new();
    let mut next = vec![obs("t1", "r1", 0, 0, false)];
    for k in 0..rounds {
        let Some(o) = next.pop() else { break };
        let out = core.on_observation(t(100 * (k as u64 + 1)), o);
        for c in commands(&out) {
            if let Action::Go(j) = c.action {
                next.push(obs("t1", "r1", c.step, j, false));
            }
        }
        all.extend(out);
    }
    all
}

#[test]
fn a_task_resumed_from_its_journal_sends_the_commands_it_would_have_sent() {
    let s = PolicySettings {
        state_dir: Some("/nonexistent".into()),
        ..settings()
    };
    let mut live = PolicyCore::new(s.clone(), keys()).unwrap();
    live.on_task_event(t(0), TaskEvent::Assigned(spec("t1", &["r1"])));
    let mut out = live.on_planned(t(10), "t1", Ok(corridor()));
    out.extend(run_misses(&mut live, 3));
    let header = journal_ops(&out).find_map(|op| match op {
        JournalOp::Create(h) => Some(Header::clone(h)),
        _ => None,
    });
    let header = header.expect("a journal header");
    let rounds: Vec<RoundRecord> = journal_ops(&out)
        .filter_map(|op| match op {
            JournalOp::Round(r) => Some(RoundRecord::clone(r)),
            _ => None,
        })
        .collect();
    assert_eq!(rounds.len(), 3);
    let last = commands(&out).pop().expect("a last command");

    let mut resumed = PolicyCore::new(s, keys()).unwrap();
    let journal = Resumed {
        header,
        rounds,
        cut_bytes: 0,
    };
    let out = resumed.resume(t(0), "/nonexistent/t1.task.jsonl".into(), journal);
    assert_eq!(count(&out, "tasks_resumed"), 1.0);
    let out = resumed.on_planned(t(5), "t1", Ok(corridor()));
    assert_eq!(commands(&out), std::slice::from_ref(&last), "{out:?}");
    assert_eq!(count(&out, "rounds_replayed"), 3.0);
    // And it goes on as the live one does.
    let Action::Go(j) = last.action else {
        panic!("a go: {last:?}")
    };
    let next = obs("t1", "r1", last.step, j, false);
    let a = commands(&live.on_observation(t(900), next.clone()));
    let b = commands(&resumed.on_observation(t(900), next));
    assert_eq!(a, b);
}

#[test]
fn with_a_state_directory_an_end_is_recorded_and_a_restarted_policy_answers_with_it() {
    let s = PolicySettings {
        state_dir: Some("/nonexistent".into()),
        ..settings()
    };
    let mut core = PolicyCore::new(s.clone(), keys()).unwrap();
    core.on_task_event(t(0), TaskEvent::Assigned(spec("t1", &["r1"])));
    core.on_planned(t(10), "t1", Ok(corridor()));
    // The robot never looks: it is lost and the task ends.
    let out = core.on_timer(t(10 + s.observation_timeout_ms));
    let end = ends(&out);
    assert_eq!(end.len(), 1, "{out:?}");
    let recorded: Vec<TaskOutcome> = journal_ops(&out)
        .filter_map(|op| match op {
            JournalOp::Finish(e) => Some(TaskOutcome::clone(e)),
            _ => None,
        })
        .collect();
    assert_eq!(recorded, end, "the end is recorded: {out:?}");
    // A policy that remembers nothing else starts no task on the repeated assignment.
    let mut restarted = PolicyCore::new(s, keys()).unwrap();
    restarted.remember_ended(recorded);
    let again = restarted.on_task_event(t(0), TaskEvent::Assigned(spec("t1", &["r1"])));
    assert_eq!(ends(&again), end, "{again:?}");
    assert!(
        !again.iter().any(|o| matches!(o, Output::Solve(_))),
        "{again:?}"
    );
}
