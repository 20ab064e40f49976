//! The monitor's core: every decision the monitor makes about what it receives and what it
//! shows, without I/O. It owns the [`FleetState`] and takes one event at a time with the time
//! ([`Now`], since the adapter started): a liveliness change, a sample, the summary timer. It
//! returns what to do ([`Output`]): a line to print, the summary to publish and hand to the
//! dashboard, a scene whose map the dashboard wants, notes for the counters. The adapter
//! (`fleet_monitor::run_with_views`) connects it to the bus, the terminal and the servers.
//!
//! What it decides, beyond the bookkeeping of [`FleetState`]:
//! - its own summary, which comes back on the `**` subscription, is not the fleet's traffic;
//! - a summary is due every period, from the start on (a late one is made up for, as tokio's
//!   interval does);
//! - the status line is printed only when it changed, so a terminal is not flooded; the JSON
//!   summary (for scripts) every period;
//! - the dashboard's map is drawn again only when a task is assigned in another scene.

use crate::{FleetState, MonitorSettings};
use sarp_bus::core::{Note, Now};
use sarp_wire::codec::decode;
use sarp_wire::keys::type_of_key;
use sarp_wire::{Envelope, TaskEvent};
use std::time::Duration;

/// The shortest summary period: a zero in the settings would make the monitor do nothing else.
pub const MIN_SUMMARY_PERIOD: Duration = Duration::from_millis(10);

/// What the monitor prints on stdout.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Print {
    Nothing,
    /// The status line, when it changes.
    StatusLine,
    /// The JSON summary, every period.
    Json,
}

/// What the core needs besides its events.
#[derive(Debug, Clone)]
pub struct CoreOptions {
    /// The key the monitor publishes its summary on (and so receives it back on).
    pub summary_key: String,
    /// How often the summary is due (at least [`MIN_SUMMARY_PERIOD`]).
    pub summary_period: Duration,
    pub print: Print,
    /// Whether the adapter can draw maps: only then does the core look for new scenes.
    pub maps: bool,
}

impl CoreOptions {
    /// The options of `settings`, for a monitor publishing on `summary_key`.
    pub fn of(settings: &MonitorSettings, summary_key: String, maps: bool) -> Self {
        let print = match (settings.print, settings.json) {
            (false, _) => Print::Nothing,
            (true, false) => Print::StatusLine,
            (true, true) => Print::Json,
        };
        Self {
            summary_key,
            summary_period: Duration::from_millis(settings.summary_period_ms),
            print,
            maps,
        }
    }
}

/// What the core asks its adapter to do, in this order.
#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    /// Print this line on stdout.
    Print(String),
    /// The summary: hand it to the dashboard and publish it on the summary key.
    Summary(serde_json::Value),
    /// A task was assigned in this scene, not the one drawn last: draw its map for the
    /// dashboard (`/api/map`).
    Map(String),
    Note(Note),
}

/// The monitor's state and decisions.
#[derive(Debug)]
pub struct MonitorCore {
    options: CoreOptions,
    state: FleetState,
    /// When the next summary is due.
    next_summary: Now,
    /// The status line printed last.
    printed: String,
    /// The scene whose map was drawn last.
    mapped: Option<String>,
}

impl MonitorCore {
    pub fn new(mut options: CoreOptions) -> Self {
        options.summary_period = options.summary_period.max(MIN_SUMMARY_PERIOD);
        Self {
            options,
            state: FleetState::default(),
            next_summary: Now::ZERO,
            printed: String::new(),
            mapped: None,
        }
    }

    /// What the monitor knows of the fleet.
    pub fn state(&self) -> &FleetState {
        &self.state
    }

    /// The summary after `now` of monitoring.
    pub fn summary(&self, now: Now) -> serde_json::Value {
        self.state.summary(now.as_secs_f64())
    }

    /// Whether a sample on `key` is the fleet's traffic: all but the monitor's own summary. The
    /// adapter counts, and hands to the live view, only those.
    pub fn takes(&self, key: &str) -> bool {
        key != self.options.summary_key
    }

    /// When the next summary is due ([`MonitorCore::on_timer`]).
    pub fn next_deadline(&self) -> Option<Now> {
        Some(self.next_summary)
    }

    /// A liveliness token joined (`alive`) or left; `wall_ns` (ns since the epoch) stamps it in
    /// the presence history. What it changes goes out with the next summary.
    pub fn on_liveliness(&mut self, _now: Now, key: &str, alive: bool, wall_ns: u64) {
        self.state.on_liveliness(key, alive, wall_ns);
    }

    /// A sample of any sarp key ([`FleetState::on_sample`]); one refused is a rejection by its
    /// reason. The monitor's own summary changes nothing.
    pub fn on_sample(&mut self, _now: Now, key: &str, bytes: &[u8]) -> Vec<Output> {
        let mut out = Vec::new();
        if !self.takes(key) {
            return out;
        }
        if let Err(why) = self.state.on_sample(key, bytes) {
            out.push(Output::Note(Note::reject(key, why)));
        }
        if let Some(scene) = self.new_scene(key, bytes) {
            self.mapped = Some(scene.clone());
            out.push(Output::Map(scene));
        }
        out
    }

    /// The scene of a task assignment in `bytes`, if maps are drawn and it is not the scene
    /// drawn last. Read apart from the checks of [`FleetState::on_sample`]: a map is only a
    /// picture, and an assignment repeated (stale) is still the task the fleet runs.
    fn new_scene(&self, key: &str, bytes: &[u8]) -> Option<String> {
        if !self.options.maps || type_of_key(key) != Some("sarp.TaskEvent") {
            return None;
        }
        match decode::<Envelope<TaskEvent>>(key, bytes).ok()?.body {
            TaskEvent::Assigned(spec) if self.mapped.as_deref() != Some(spec.scene.as_str()) => {
                Some(spec.scene)
            }
            _ => None,
        }
    }

    /// The summary timer: when it is due, the line to print (if any) and the summary.
    pub fn on_timer(&mut self, now: Now) -> Vec<Output> {
        let mut out = Vec::new();
        if now < self.next_summary {
            return out;
        }
        self.next_summary += self.options.summary_period;
        let summary = self.summary(now);
        match self.options.print {
            Print::Nothing => {}
            Print::Json => out.push(Output::Print(summary.to_string())),
            Print::StatusLine => {
                let line = self.state.status_line();
                if line != self.printed {
                    self.printed = line.clone();
                    out.push(Output::Print(line));
                }
            }
        }
        out.push(Output::Summary(summary));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{ENDED_TASKS_KEPT, HISTORY_WINDOW};
    use sarp_wire::codec::encode;
    use sarp_wire::{Reason, Status, TaskOutcome, TaskSpec};

    const PERIOD: Duration = Duration::from_millis(100);
    const TASKS: &str = "sarp/f/tasks";

    fn core(print: Print, maps: bool) -> MonitorCore {
        MonitorCore::new(CoreOptions {
            summary_key: "sarp/f/fleet/summary".into(),
            summary_period: PERIOD,
            print,
            maps,
        })
    }

    fn ms(ms: u64) -> Now {
        Duration::from_millis(ms)
    }

    fn printed(out: &[Output]) -> Vec<&str> {
        out.iter()
            .filter_map(|o| match o {
                Output::Print(l) => Some(l.as_str()),
                _ => None,
            })
            .collect()
    }

    fn assigned(seq: u64, task: &str, scene: &str) -> Vec<u8> {
        let spec = TaskSpec {
            task_id: task.into(),
            scene: scene.into(),
            target: "Pot".into(),
            robots: vec!["r1".into()],
            start_waypoints: vec![0],
            seed: 1,
        };
        encode(&Envelope::new("policy", seq, 1, TaskEvent::Assigned(spec)))
    }

    fn ended(seq: u64, task: &str) -> Vec<u8> {
        let outcome = TaskOutcome {
            task_id: task.into(),
            reported_location: Some(3),
            total_cost: 1.0,
            steps: 2,
            reason: "reported".into(),
        };
        encode(&Envelope::new("policy", seq, 2, TaskEvent::Ended(outcome)))
    }

    #[test]
    fn a_robot_token_appears_and_goes() {
        let mut c = core(Print::StatusLine, false);
        let key = "sarp/f/robot/r1/alive";
        assert_eq!(
            printed(&c.on_timer(ms(0))),
            ["fleet: robots up: none | services up: 0"]
        );
        c.on_liveliness(ms(10), key, true, 1_000);
        assert_eq!(
            printed(&c.on_timer(ms(100))),
            ["fleet: robots up: r1 | services up: 0"]
        );
        c.on_liveliness(ms(150), key, false, 2_000);
        assert_eq!(
            printed(&c.on_timer(ms(200))),
            ["fleet: robots up: none | left: r1 | services up: 0"]
        );
        let history: Vec<_> = c.state().history.iter().cloned().collect();
        assert_eq!(
            history,
            [
                (1_000, key.to_owned(), true),
                (2_000, key.to_owned(), false)
            ],
            "stamped by the wall clock handed in"
        );
    }

    #[test]
    fn the_status_line_is_printed_only_when_it_changes() {
        let mut c = core(Print::StatusLine, false);
        assert_eq!(printed(&c.on_timer(ms(0))).len(), 1);
        let out = c.on_timer(ms(100));
        assert!(printed(&out).is_empty(), "nothing changed");
        assert!(matches!(out[..], [Output::Summary(_)]), "a summary still");
        // Traffic alone does not change the line.
        let status = encode(&Envelope::new("p", 0, 1, Status::new("policy", "0")));
        assert!(c
            .on_sample(ms(150), "sarp/f/status/policy/0", &status)
            .is_empty());
        assert!(printed(&c.on_timer(ms(200))).is_empty());
        c.on_liveliness(ms(250), "sarp/f/service/policy/0/alive", true, 1);
        assert_eq!(
            printed(&c.on_timer(ms(300))),
            ["fleet: robots up: none | services up: 1"]
        );
    }

    #[test]
    fn json_summaries_are_printed_every_period_and_nothing_when_quiet() {
        let mut c = core(Print::Json, false);
        for t in [0, 100, 200] {
            let out = c.on_timer(ms(t));
            let [Output::Print(line), Output::Summary(s)] = &out[..] else {
                panic!("{out:?}")
            };
            assert_eq!(line, &s.to_string());
            assert_eq!(s["elapsed_s"], t as f64 / 1000.0);
        }
        let mut quiet = core(Print::Nothing, false);
        assert!(matches!(quiet.on_timer(ms(0))[..], [Output::Summary(_)]));
    }

    #[test]
    fn a_summary_is_due_every_period_from_the_start() {
        let mut c = core(Print::Nothing, false);
        assert_eq!(c.next_deadline(), Some(ms(0)));
        assert_eq!(c.on_timer(ms(0)).len(), 1);
        assert_eq!(c.next_deadline(), Some(ms(100)));
        assert!(c.on_timer(ms(99)).is_empty(), "not yet due");
        // A loop held up for three periods makes them up, one summary each.
        assert_eq!(c.on_timer(ms(350)).len(), 1);
        assert_eq!(c.next_deadline(), Some(ms(200)));
        assert_eq!(c.on_timer(ms(351)).len(), 1);
        assert_eq!(c.on_timer(ms(352)).len(), 1);
        assert_eq!(c.next_deadline(), Some(ms(400)));
        let zero = MonitorCore::new(CoreOptions {
            summary_period: Duration::ZERO,
            ..c.options.clone()
        });
        assert_eq!(zero.options.summary_period, MIN_SUMMARY_PERIOD);
    }

    #[test]
    fn a_task_assigned_then_ended() {
        let mut c = core(Print::StatusLine, true);
        c.on_timer(ms(0));
        assert_eq!(
            c.on_sample(ms(1), TASKS, &assigned(0, "t1", "FloorPlan1")),
            [Output::Map("FloorPlan1".into())]
        );
        let line = "fleet: robots up: none | services up: 0 | task t1 (Pot in FloorPlan1) running";
        assert_eq!(printed(&c.on_timer(ms(100))), [line]);
        // The same scene again (a repeated assignment, another task): no new map.
        assert!(c
            .on_sample(ms(2), TASKS, &assigned(1, "t2", "FloorPlan1"))
            .is_empty());
        c.on_sample(ms(3), TASKS, &ended(2, "t1"));
        c.on_sample(ms(4), TASKS, &ended(3, "t2"));
        assert_eq!(
            printed(&c.on_timer(ms(200))),
            [
                "fleet: robots up: none | services up: 0 | task t2 (Pot in FloorPlan1) \
              ended reported: waypoint 3, cost 1.0, 2 rounds"
            ]
        );
        assert_eq!(c.state().tasks["t1"]["state"], "ended");
        assert_eq!(
            c.on_sample(ms(5), TASKS, &assigned(4, "t3", "FloorPlan2")),
            [Output::Map("FloorPlan2".into())]
        );
        // Without maps, no scene is looked for.
        let mut blind = core(Print::Nothing, false);
        assert!(blind
            .on_sample(ms(1), TASKS, &assigned(0, "t1", "FloorPlan1"))
            .is_empty());
    }

    #[test]
    fn a_refused_sample_is_a_rejection_and_the_own_summary_is_not_traffic() {
        let mut c = core(Print::Nothing, true);
        let bytes = assigned(5, "t1", "FloorPlan1");
        c.on_sample(ms(1), TASKS, &bytes);
        let again = c.on_sample(ms(2), TASKS, &bytes);
        let [Output::Note(Note::Reject { key, why })] = &again[..] else {
            panic!("{again:?}")
        };
        assert_eq!((key.as_str(), why.reason()), (TASKS, Reason::StaleSeq));
        let own = "sarp/f/fleet/summary";
        assert!(!c.takes(own) && c.takes(TASKS));
        assert!(c.on_sample(ms(3), own, b"{}").is_empty());
        let counted: u64 = c.state().counts.values().sum();
        assert_eq!(counted, 2, "the two assignments only");
    }

    #[test]
    fn what_the_core_keeps_stays_bounded() {
        let mut c = core(Print::StatusLine, false);
        for i in 0..(ENDED_TASKS_KEPT + 5) as u64 {
            let task = format!("t{i}");
            c.on_sample(ms(i), TASKS, &assigned(2 * i, &task, "FloorPlan1"));
            c.on_sample(ms(i), TASKS, &ended(2 * i + 1, &task));
            for r in 0..10 {
                let key = format!("sarp/f/robot/r{r}/alive");
                c.on_liveliness(ms(i), &key, i % 2 == 0, i);
            }
        }
        assert_eq!(c.state().tasks.len(), ENDED_TASKS_KEPT);
        assert!(!c.state().tasks.contains_key("t0"));
        assert_eq!(c.state().history.len(), HISTORY_WINDOW);
        assert_eq!(c.state().alive.len(), 10);
        let s = c.summary(ms(1_000));
        assert_eq!(s["presence_changes"], (ENDED_TASKS_KEPT as u64 + 5) * 10);
        assert_eq!(s["elapsed_s"], 1.0);
    }
}
