//! What the monitor knows of the fleet, and how it shows it: [`FleetState`] takes each
//! liveliness change and each sample and keeps presence, message counts, sequence numbers,
//! latencies, tasks, statuses and robots, each table bounded so that a monitor running for
//! months, or fed made-up ids by a hostile peer, keeps a flat memory. No I/O and no clock: the
//! stamps it records come with the events, and the summary is told how long it has been.

use sarp_wire::codec::decode;
use sarp_wire::envelope::{peek_header, SeqVerdict};
use sarp_wire::keys::type_of_key;
use sarp_wire::validate::check_envelope;
use sarp_wire::{
    Command, Envelope, Observation, Rejection, SeqTracker, Status, TaskEvent, Validate, WireType,
};
use serde_json::json;
use std::collections::{BTreeMap, VecDeque};

/// Everything the monitor has seen.
#[derive(Debug, Default)]
pub struct FleetState {
    /// Liveliness key -> alive now.
    pub alive: BTreeMap<String, bool>,
    /// (time ns, key, joined) of the last [`HISTORY_WINDOW`] presence changes.
    pub history: VecDeque<(u64, String, bool)>,
    /// Presence changes seen in all.
    pub presence_changes: u64,
    /// Tokens that left, in the order they left: the [`DEPARTED_KEPT`] newest are shown.
    departed: VecDeque<String>,
    /// New tokens not tracked because [`TOKENS_KEPT`] were: a peer declaring made-up tokens.
    pub tokens_untracked: u64,
    /// Messages per key class (the key's wire type).
    pub counts: BTreeMap<String, u64>,
    /// Per sender and key: sequence bookkeeping.
    pub seq: SeqTracker,
    /// (robot, step) -> stamp of its observation.
    observed: BTreeMap<(String, u32), u64>,
    /// The last [`LATENCY_WINDOW`] observation-to-command latencies (ms).
    pub latencies_ms: VecDeque<f64>,
    /// Task id -> progress (running tasks, and the last [`ENDED_TASKS_KEPT`] ended ones).
    pub tasks: BTreeMap<String, serde_json::Value>,
    ended: VecDeque<String>,
    pub statuses: BTreeMap<String, Status>,
    /// Robot id -> what it last did (the dashboard's robot table).
    pub robots: BTreeMap<String, RobotView>,
}

/// A robot as the dashboard shows it.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct RobotView {
    /// Its waypoint after its last observation.
    pub waypoint: Option<u32>,
    /// Its last command's action, e.g. `Go(3)`.
    pub last_command: Option<String>,
    /// The stamp of its last observation or command (ns since the epoch).
    pub last_seen_ns: u64,
}

/// Upper bounds (ms) of the latency histogram's buckets; the last bucket is everything above.
pub const LATENCY_BUCKETS_MS: [f64; 10] =
    [1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0, 1000.0];

/// The monitor runs for months: what it keeps per event is bounded, so its memory stays flat.
pub const LATENCY_WINDOW: usize = 10_000;
pub const HISTORY_WINDOW: usize = 1_000;
pub const ENDED_TASKS_KEPT: usize = 100;
/// Observations waiting for their command; older ones (a lost robot's) are dropped.
const OBSERVED_KEPT: usize = 10_000;
/// Robots shown (the least recently heard from goes first), running tasks besides the ended
/// ones, and services' statuses: bounded, since their ids come from the messages.
pub const ROBOTS_KEPT: usize = 4_096;
pub const TASKS_KEPT: usize = 1_000;
pub const STATUSES_KEPT: usize = 4_096;
/// Liveliness tokens that left and are still shown as gone (the oldest departure is
/// forgotten first): a peer declaring and undeclaring made-up tokens cannot grow the table.
pub const DEPARTED_KEPT: usize = 1_024;
/// Liveliness tokens tracked at once; a new one beyond it is counted (`tokens_untracked`),
/// not kept. A fleet of a hundred robots and its services holds a few hundred.
pub const TOKENS_KEPT: usize = 16_384;

/// Counts per [`LATENCY_BUCKETS_MS`] bucket, plus one for everything above the last bound.
fn histogram(latencies_ms: &[f64]) -> Vec<u64> {
    let mut h = vec![0u64; LATENCY_BUCKETS_MS.len() + 1];
    for l in latencies_ms {
        let i = LATENCY_BUCKETS_MS
            .iter()
            .position(|b| l <= b)
            .unwrap_or(LATENCY_BUCKETS_MS.len());
        h[i] += 1;
    }
    h
}

fn percentile(sorted: &[f64], p: f64) -> Option<f64> {
    if sorted.is_empty() {
        return None;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    Some(sorted[i.min(sorted.len() - 1)])
}

impl FleetState {
    /// A liveliness token joined or left; `wall_ns` (ns since the epoch) stamps it in the
    /// history.
    pub fn on_liveliness(&mut self, key: &str, joined: bool, wall_ns: u64) {
        if !self.alive.contains_key(key) && self.alive.len() >= TOKENS_KEPT {
            self.tokens_untracked += 1;
            return;
        }
        self.alive.insert(key.to_owned(), joined);
        if !joined {
            self.departed.push_back(key.to_owned());
            while self.departed.len() > DEPARTED_KEPT {
                if let Some(old) = self.departed.pop_front() {
                    // Gone still (it may have come back since it left: then it stays).
                    if self.alive.get(&old) == Some(&false) && !self.departed.contains(&old) {
                        self.alive.remove(&old);
                    }
                }
            }
        }
        self.history.push_back((wall_ns, key.to_owned(), joined));
        self.presence_changes += 1;
        while self.history.len() > HISTORY_WINDOW {
            self.history.pop_front();
        }
    }

    /// One sample of any sarp key. Every sample counts (per key class, and by its envelope's
    /// sequence number); on the keys the monitor reads (observations, commands, statuses,
    /// task events) a message is used only if it decodes, passes `sarp_wire::validate`'s
    /// checks and is not stale (sent before one already accepted from its sender on its key),
    /// and the error says why not (the monitor counts it as `rejected.<reason>`).
    pub fn on_sample(&mut self, key: &str, bytes: &[u8]) -> Result<(), Rejection> {
        let kind = type_of_key(key).unwrap_or("other");
        *self.counts.entry(kind.to_owned()).or_insert(0) += 1;
        match kind {
            "sarp.Observation" => {
                let e = self.read::<Observation>(key, bytes)?;
                self.on_observation(e);
                Ok(())
            }
            "sarp.Command" => {
                let e = self.read::<Command>(key, bytes)?;
                self.on_command(e)
            }
            "sarp.TaskEvent" => {
                let e = self.read::<TaskEvent>(key, bytes)?;
                self.on_task_event(e)
            }
            "sarp.Status" => {
                let e = self.read::<Status>(key, bytes)?;
                self.on_status(e)
            }
            _ => {
                // Counted by its sequence number only: the monitor does not read it.
                if let Some(h) = peek_header(bytes) {
                    self.seq
                        .observe_stamped(&format!("{}@{key}", h.sender), h.seq, h.stamp_ns);
                }
                Ok(())
            }
        }
    }

    /// A robot's observation: its waypoint, and the stamp its next command is measured from.
    fn on_observation(&mut self, e: Envelope<Observation>) {
        self.robot(&e.body.robot_id).waypoint = Some(e.body.waypoint);
        let r = self.robot(&e.body.robot_id);
        r.last_seen_ns = r.last_seen_ns.max(e.stamp_ns);
        self.observed
            .insert((e.body.robot_id, e.body.step), e.stamp_ns);
        if self.observed.len() > OBSERVED_KEPT {
            // The smallest keys: a robot that went silent long ago.
            self.observed.pop_first();
        }
    }

    /// A command: the robot's last action, the latency from the observation it answers, the
    /// task's step and belief.
    fn on_command(&mut self, e: Envelope<Command>) -> Result<(), Rejection> {
        let r = self.robot(&e.body.robot_id);
        r.last_command = Some(format!("{:?}", e.body.action));
        r.last_seen_ns = r.last_seen_ns.max(e.stamp_ns);
        let prev = (e.body.robot_id.clone(), e.body.step.saturating_sub(1));
        if let Some(t) = self.observed.remove(&prev) {
            self.latencies_ms
                .push_back(e.stamp_ns.saturating_sub(t) as f64 / 1e6);
            while self.latencies_ms.len() > LATENCY_WINDOW {
                self.latencies_ms.pop_front();
            }
        }
        let p = self.task(&e.body.task_id)?;
        p["last_step"] = json!(e.body.step);
        p["belief"] = json!(e.body.belief);
        Ok(())
    }

    fn on_task_event(&mut self, e: Envelope<TaskEvent>) -> Result<(), Rejection> {
        match e.body {
            TaskEvent::Assigned(s) => {
                let p = self.task(&s.task_id)?;
                p["state"] = json!("running");
                p["robots"] = json!(s.robots);
                p["target"] = json!(s.target);
                p["scene"] = json!(s.scene);
            }
            TaskEvent::RobotLost { task_id, robot_id } => {
                let p = self.task(&task_id)?;
                let mut lost = p["lost"].as_array().cloned().unwrap_or_default();
                if lost.len() < sarp_wire::validate::MAX_TASK_ROBOTS {
                    lost.push(json!(robot_id));
                }
                p["lost"] = json!(lost);
            }
            TaskEvent::Ended(o) => {
                let p = self.task(&o.task_id)?;
                p["state"] = json!("ended");
                p["outcome"] = serde_json::to_value(&o).unwrap_or_default();
                self.ended.push_back(o.task_id.clone());
                while self.ended.len() > ENDED_TASKS_KEPT {
                    if let Some(old) = self.ended.pop_front() {
                        self.tasks.remove(&old);
                    }
                }
            }
        }
        Ok(())
    }

    fn on_status(&mut self, e: Envelope<Status>) -> Result<(), Rejection> {
        let name = format!("{}/{}", e.body.service, e.body.instance);
        if !self.statuses.contains_key(&name) && self.statuses.len() >= STATUSES_KEPT {
            return Err(Rejection::Overloaded("the status table"));
        }
        self.statuses.insert(name, e.body);
        Ok(())
    }

    /// Decodes and checks a message on a key the monitor reads, then its sequence number
    /// (only a message that passed the rest moves the sender's record).
    fn read<B: Validate>(&mut self, key: &str, bytes: &[u8]) -> Result<Envelope<B>, Rejection>
    where
        Envelope<B>: WireType,
    {
        let e = decode::<Envelope<B>>(key, bytes)?;
        check_envelope(key, &e)?;
        match self
            .seq
            .observe_stamped(&format!("{}@{key}", e.sender), e.seq, e.stamp_ns)
        {
            SeqVerdict::Duplicate { last } => Err(Rejection::StaleSeq { seq: e.seq, last }),
            _ => Ok(e),
        }
    }

    /// A robot's view, made room for if new: the robot heard from least recently goes when
    /// [`ROBOTS_KEPT`] are known (ids made up by a hostile peer cannot grow the table).
    fn robot(&mut self, id: &str) -> &mut RobotView {
        if !self.robots.contains_key(id) && self.robots.len() >= ROBOTS_KEPT {
            if let Some(old) = self
                .robots
                .iter()
                .min_by_key(|(_, r)| r.last_seen_ns)
                .map(|(k, _)| k.clone())
            {
                self.robots.remove(&old);
            }
        }
        self.robots.entry(id.to_owned()).or_default()
    }

    /// A task's progress; a new task when [`TASKS_KEPT`] are known besides the ended ones is
    /// refused (`overloaded`): commands and events of made-up tasks cannot grow the table.
    fn task(&mut self, id: &str) -> Result<&mut serde_json::Value, Rejection> {
        if !self.tasks.contains_key(id) && self.tasks.len() >= TASKS_KEPT + ENDED_TASKS_KEPT {
            return Err(Rejection::Overloaded("the task table"));
        }
        Ok(self.tasks.entry(id.to_owned()).or_insert_with(|| json!({})))
    }

    /// One short line for a person: who is up, how the tasks go, what was rejected or lost.
    /// It holds no rates or clocks, so it changes only when something a person cares about
    /// does (the monitor prints it then).
    pub fn status_line(&self) -> String {
        let mut robots_up = Vec::new();
        let mut robots_left = Vec::new();
        let (mut services_up, mut services_left) = (0, 0);
        for (key, alive) in &self.alive {
            let chunks: Vec<&str> = key.split('/').collect();
            match chunks[..] {
                [_, _, "robot", id, "alive"] if *alive => robots_up.push(id),
                [_, _, "robot", id, "alive"] => robots_left.push(id),
                [_, _, "service", ..] if *alive => services_up += 1,
                [_, _, "service", ..] => services_left += 1,
                _ => {}
            }
        }
        let mut parts = vec![format!(
            "robots up: {}",
            if robots_up.is_empty() {
                "none".to_owned()
            } else {
                robots_up.join(" ")
            }
        )];
        if !robots_left.is_empty() {
            parts.push(format!("left: {}", robots_left.join(" ")));
        }
        parts.push(format!("services up: {services_up}"));
        if services_left > 0 {
            parts.push(format!("services gone: {services_left}"));
        }
        let last_ended = self.ended.back();
        for (id, t) in &self.tasks {
            let running = t["state"] == "running";
            if !running && Some(id) != last_ended {
                continue;
            }
            let what = match (t["target"].as_str(), t["scene"].as_str()) {
                (Some(target), Some(scene)) => format!(" ({target} in {scene})"),
                _ => String::new(),
            };
            let step = t["last_step"].as_u64().map(|s| format!(", step {s}"));
            let state = if running {
                format!("running{}", step.unwrap_or_default())
            } else {
                let o = &t["outcome"];
                let at = o["reported_location"]
                    .as_u64()
                    .map(|l| format!("waypoint {l}"))
                    .unwrap_or_else(|| "nothing".into());
                format!(
                    "ended {}: {at}, cost {:.1}, {} rounds",
                    o["reason"].as_str().unwrap_or("?"),
                    o["total_cost"].as_f64().unwrap_or(f64::NAN),
                    o["steps"]
                )
            };
            let lost = t["lost"]
                .as_array()
                .filter(|l| !l.is_empty())
                .map(|l| {
                    let ids: Vec<&str> = l.iter().filter_map(|r| r.as_str()).collect();
                    format!(", lost {}", ids.join(" "))
                })
                .unwrap_or_default();
            parts.push(format!("task {id}{what} {state}{lost}"));
        }
        let rejected: u64 = self.statuses.values().map(|s| s.rejected).sum();
        if rejected > 0 {
            parts.push(format!("rejected {rejected}"));
        }
        if self.seq.missing > 0 || self.seq.duplicates > 0 {
            parts.push(format!(
                "lost {}, duplicates {}",
                self.seq.missing, self.seq.duplicates
            ));
        }
        format!("fleet: {}", parts.join(" | "))
    }

    /// The JSON summary after `elapsed_s` seconds of monitoring.
    pub fn summary(&self, elapsed_s: f64) -> serde_json::Value {
        let mut lat: Vec<f64> = self.latencies_ms.iter().copied().collect();
        lat.sort_by(f64::total_cmp);
        let rates: BTreeMap<&String, f64> = self
            .counts
            .iter()
            .map(|(k, c)| (k, *c as f64 / elapsed_s.max(1e-9)))
            .collect();
        let alive: Vec<&String> = self
            .alive
            .iter()
            .filter(|(_, a)| **a)
            .map(|(k, _)| k)
            .collect();
        let left: Vec<&String> = self
            .alive
            .iter()
            .filter(|(_, a)| !**a)
            .map(|(k, _)| k)
            .collect();
        json!({
            "elapsed_s": elapsed_s,
            "alive": alive,
            "left": left,
            "presence_changes": self.presence_changes,
            "tokens_untracked": self.tokens_untracked,
            "tasks": self.tasks,
            "messages": self.counts,
            "rates_per_s": rates,
            "latency_ms": {"count": lat.len(), "p50": percentile(&lat, 0.5), "p99": percentile(&lat, 0.99),
                "buckets_ms": LATENCY_BUCKETS_MS, "histogram": histogram(&lat)},
            "robots": self.robots.iter().map(|(id, r)| {
                let alive = self.alive.iter().any(|(k, a)| *a && k.ends_with(&format!("/robot/{id}/alive")));
                (id.clone(), json!({"alive": alive, "waypoint": r.waypoint, "last_command": r.last_command, "last_seen_ns": r.last_seen_ns}))
            }).collect::<BTreeMap<_, _>>(),
            "lost": self.seq.missing,
            "gaps": self.seq.gaps,
            "duplicates": self.seq.duplicates,
            "services": self.statuses.iter().map(|(k, s)| {
                let alive = self.status_alive(k, s);
                (k.clone(), json!({"alive": alive, "received": s.received, "rejected": s.rejected, "published": s.published, "gaps": s.gaps, "duplicates": s.duplicates, "uptime_s": s.uptime_s}))
            }).collect::<BTreeMap<_, _>>(),
        })
    }
}

impl FleetState {
    /// Whether the sender of status `key` (`service/instance`) is up: by its service token, or,
    /// for a robot's own process (a simulated robot reports a status but holds its robot's
    /// token, `robot/<id>/alive`, not a service token), by the token of the robot it names.
    fn status_alive(&self, key: &str, status: &Status) -> bool {
        let service = format!("/service/{key}/alive");
        let robot = format!("/robot/{}/alive", status.instance);
        let mut has_service_token = false;
        let mut robot_alive = false;
        for (k, &a) in &self.alive {
            if k.ends_with(&service) {
                if a {
                    return true;
                }
                has_service_token = true;
            } else if k.ends_with(&robot) {
                robot_alive |= a;
            }
        }
        !has_service_token && robot_alive
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Isometry3;
    use sarp_wire::codec::encode;
    use sarp_wire::{Action, TargetObservation};

    fn obs(step: u32) -> Observation {
        Observation {
            task_id: "t".into(),
            robot_id: "r1".into(),
            step,
            action: None,
            observation: TargetObservation::NotDetected,
            waypoint: 0,
            pose: Isometry3::identity(),
            cost: 0.0,
            local_graph_seq: None,
        }
    }

    fn accept(s: &mut FleetState, key: &str, bytes: &[u8]) {
        s.on_sample(key, bytes).expect("accepted");
    }

    #[test]
    fn made_up_liveliness_tokens_cannot_grow_the_table() {
        let mut s = FleetState::default();
        let robot = "sarp/f/robot/r1/alive";
        s.on_liveliness(robot, true, 0);
        // A peer declaring and undeclaring made-up tokens: only the newest departures stay.
        for i in 0..DEPARTED_KEPT * 3 {
            let key = format!("sarp/f/robot/x{i}/alive");
            s.on_liveliness(&key, true, 1);
            s.on_liveliness(&key, false, 2);
        }
        assert_eq!(
            s.alive.len(),
            DEPARTED_KEPT + 1,
            "the newest departures and r1"
        );
        assert_eq!(
            s.alive.get(robot),
            Some(&true),
            "a live robot is never dropped"
        );
        let newest = format!("sarp/f/robot/x{}/alive", DEPARTED_KEPT * 3 - 1);
        assert_eq!(s.alive.get(&newest), Some(&false), "shown as gone");
        assert!(!s.alive.contains_key("sarp/f/robot/x0/alive"));
        // A robot that left and came back is shown alive.
        s.on_liveliness(robot, false, 3);
        s.on_liveliness(robot, true, 4);
        assert_eq!(s.alive.get(robot), Some(&true));
        // Made-up tokens that stay declared: at most TOKENS_KEPT, the rest counted.
        let room = TOKENS_KEPT - s.alive.len();
        for i in 0..TOKENS_KEPT + 5 {
            s.on_liveliness(&format!("sarp/f/service/y/{i}/alive"), true, 5);
        }
        assert_eq!(s.alive.len(), TOKENS_KEPT);
        let untracked = (TOKENS_KEPT + 5 - room) as u64;
        assert_eq!(s.tokens_untracked, untracked);
        assert_eq!(s.history.len(), HISTORY_WINDOW);
        assert_eq!(s.summary(1.0)["tokens_untracked"], untracked);
        // Its own tokens still change.
        s.on_liveliness(robot, false, 6);
        assert_eq!(s.alive.get(robot), Some(&false));
    }

    #[test]
    fn hostile_samples_are_refused_with_their_reason_and_tables_stay_bounded() {
        use sarp_wire::Reason;
        let mut s = FleetState::default();
        let ok = "sarp/f/robot/r1/observation";
        let reason = |s: &mut FleetState, key: &str, bytes: &[u8]| {
            s.on_sample(key, bytes).unwrap_err().reason()
        };
        assert_eq!(reason(&mut s, ok, &[0xFF; 20]), Reason::Undecodable);
        let mut nan = obs(0);
        nan.pose.translation.vector.x = f64::NAN;
        let bytes = encode(&Envelope::new("r1", 0, 1, nan));
        assert_eq!(reason(&mut s, ok, &bytes), Reason::InvalidContent);
        let mut other = obs(0);
        other.robot_id = "r2".into();
        let bytes = encode(&Envelope::new("r1", 0, 1, other));
        assert_eq!(reason(&mut s, ok, &bytes), Reason::RobotMismatch);
        let bytes = encode(&Envelope::new("p", 0, 1, Status::new("policy", "0")));
        assert_eq!(
            reason(&mut s, "sarp/f/status/inference/0", &bytes),
            Reason::KeyMismatch
        );
        assert!(
            s.robots.is_empty() && s.statuses.is_empty(),
            "nothing refused is shown"
        );
        // Made-up robots and tasks: the tables stay bounded.
        for i in 0..ROBOTS_KEPT + 10 {
            let mut o = obs(0);
            o.robot_id = format!("x{i}");
            let key = format!("sarp/f/robot/x{i}/observation");
            accept(&mut s, &key, &encode(&Envelope::new("r", 0, i as u64, o)));
        }
        assert_eq!(s.robots.len(), ROBOTS_KEPT);
        let mut refused = 0;
        for i in 0..TASKS_KEPT + ENDED_TASKS_KEPT + 10 {
            let cmd = Command {
                task_id: format!("t{i}"),
                robot_id: "r1".into(),
                step: 1,
                action: Action::Go(0),
                belief: vec![1.0],
                biased: false,
            };
            let bytes = encode(&Envelope::new("p", i as u64, 1, cmd));
            if s.on_sample("sarp/f/robot/r1/command", &bytes).is_err() {
                refused += 1;
            }
        }
        assert_eq!(s.tasks.len(), TASKS_KEPT + ENDED_TASKS_KEPT);
        assert_eq!(refused, 10);
    }

    #[test]
    fn latency_loss_duplicates_and_presence() {
        let mut s = FleetState::default();
        let (ok, ck) = ("sarp/f/robot/r1/observation", "sarp/f/robot/r1/command");
        accept(
            &mut s,
            ok,
            &encode(&Envelope::new("r1", 0, 1_000_000, obs(0))),
        );
        let cmd = Command {
            task_id: "t".into(),
            robot_id: "r1".into(),
            step: 1,
            action: Action::Go(2),
            belief: vec![1.0],
            biased: false,
        };
        accept(
            &mut s,
            ck,
            &encode(&Envelope::new("policy", 0, 3_500_000, cmd)),
        );
        assert_eq!(s.latencies_ms, [2.5]);
        // seq 3 after 0: two lost; then 3 again: a duplicate.
        accept(
            &mut s,
            ok,
            &encode(&Envelope::new("r1", 3, 4_000_000, obs(1))),
        );
        let again = s.on_sample(ok, &encode(&Envelope::new("r1", 3, 4_000_000, obs(1))));
        assert_eq!(again.unwrap_err().reason(), sarp_wire::Reason::StaleSeq);
        s.on_liveliness("sarp/f/robot/r1/alive", true, 1);
        s.on_liveliness("sarp/f/robot/r1/alive", false, 2);
        let j = s.summary(1.0);
        assert_eq!(j["lost"], 2);
        assert_eq!(j["duplicates"], 1);
        assert_eq!(j["left"][0], "sarp/f/robot/r1/alive");
        assert_eq!(j["messages"]["sarp.Observation"], 3);
        assert_eq!(j["latency_ms"]["p50"], 2.5);
        assert_eq!(j["latency_ms"]["histogram"][2], 1, "2.5 ms is in (2, 5]");
        assert_eq!(j["latency_ms"]["histogram"].as_array().unwrap().len(), 11);
        assert_eq!(j["robots"]["r1"]["waypoint"], 0);
        assert_eq!(j["robots"]["r1"]["last_command"], "Go(2)");
        assert_eq!(j["robots"]["r1"]["alive"], false, "its token went");
        assert_eq!(j["tasks"]["t"]["belief"][0], 1.0);
    }

    #[test]
    fn a_robot_process_status_is_alive_by_its_robot_token() {
        let mut s = FleetState::default();
        let status = Status::new;
        for (svc, inst) in [("sim-robot", "r1"), ("policy", "0")] {
            let key = format!("sarp/f/status/{svc}/{inst}");
            accept(
                &mut s,
                &key,
                &encode(&Envelope::new(svc, 0, 1, status(svc, inst))),
            );
        }
        s.on_liveliness("sarp/f/robot/r1/alive", true, 1);
        s.on_liveliness("sarp/f/service/policy/0/alive", true, 1);
        let j = s.summary(1.0);
        assert_eq!(j["services"]["sim-robot/r1"]["alive"], true, "{j}");
        assert_eq!(j["services"]["policy/0"]["alive"], true);
        s.on_liveliness("sarp/f/robot/r1/alive", false, 2);
        s.on_liveliness("sarp/f/service/policy/0/alive", false, 2);
        let j = s.summary(1.0);
        assert_eq!(j["services"]["sim-robot/r1"]["alive"], false);
        assert_eq!(j["services"]["policy/0"]["alive"], false);
    }

    #[test]
    fn the_status_line_says_who_is_up_and_how_tasks_go() {
        let mut s = FleetState::default();
        assert_eq!(s.status_line(), "fleet: robots up: none | services up: 0");
        s.on_liveliness("sarp/f/robot/r1/alive", true, 1);
        s.on_liveliness("sarp/f/robot/r2/alive", true, 1);
        s.on_liveliness("sarp/f/service/policy/0/alive", true, 1);
        let tk = "sarp/f/tasks";
        let spec = sarp_wire::TaskSpec {
            task_id: "t1".into(),
            scene: "FloorPlan1".into(),
            target: "Pot".into(),
            robots: vec!["r1".into(), "r2".into()],
            start_waypoints: vec![4, 1],
            seed: 1,
        };
        accept(
            &mut s,
            tk,
            &encode(&Envelope::new("policy", 0, 1, TaskEvent::Assigned(spec))),
        );
        let before = s.status_line();
        assert_eq!(
            before,
            "fleet: robots up: r1 r2 | services up: 1 | task t1 (Pot in FloorPlan1) running"
        );
        // Traffic alone (a status with nothing rejected) does not change the line.
        accept(
            &mut s,
            "sarp/f/robot/r1/observation",
            &encode(&Envelope::new("r1", 0, 1, obs(0))),
        );
        assert_eq!(s.status_line(), before);
        s.on_liveliness("sarp/f/robot/r2/alive", false, 2);
        let outcome = sarp_wire::TaskOutcome {
            task_id: "t1".into(),
            reported_location: Some(3),
            total_cost: 23.21,
            steps: 3,
            reason: "reported".into(),
        };
        accept(
            &mut s,
            tk,
            &encode(&Envelope::new("policy", 1, 2, TaskEvent::Ended(outcome))),
        );
        assert_eq!(
            s.status_line(),
            "fleet: robots up: r1 | left: r2 | services up: 1 | task t1 (Pot in FloorPlan1) \
             ended reported: waypoint 3, cost 23.2, 3 rounds"
        );
    }

    #[test]
    fn what_the_monitor_keeps_is_bounded() {
        let mut s = FleetState::default();
        let ok = "sarp/f/robot/r1/observation";
        let ck = "sarp/f/robot/r1/command";
        let tk = "sarp/f/tasks";
        for step in 0..(LATENCY_WINDOW as u32 + 50) {
            let mut o = obs(step);
            o.step = step;
            accept(&mut s, ok, &encode(&Envelope::new("r1", step as u64, 1, o)));
            let cmd = Command {
                task_id: "t".into(),
                robot_id: "r1".into(),
                step: step + 1,
                action: Action::Go(0),
                belief: vec![1.0],
                biased: false,
            };
            accept(
                &mut s,
                ck,
                &encode(&Envelope::new("policy", step as u64, 2, cmd)),
            );
        }
        assert_eq!(s.latencies_ms.len(), LATENCY_WINDOW);
        assert!(s.observed.is_empty(), "used observations are dropped");
        for i in 0..(ENDED_TASKS_KEPT + 20) {
            let o = sarp_wire::TaskOutcome {
                task_id: format!("t{i}"),
                reported_location: None,
                total_cost: 0.0,
                steps: 1,
                reason: "reported".into(),
            };
            accept(
                &mut s,
                tk,
                &encode(&Envelope::new("policy", i as u64, 3, TaskEvent::Ended(o))),
            );
        }
        assert_eq!(
            s.tasks.len(),
            ENDED_TASKS_KEPT + 1,
            "the last ended tasks and t"
        );
        assert!(!s.tasks.contains_key("t0"));
        for i in 0..(HISTORY_WINDOW + 10) {
            s.on_liveliness("sarp/f/robot/r1/alive", i % 2 == 0, i as u64);
        }
        assert_eq!(s.history.len(), HISTORY_WINDOW);
        assert_eq!(
            s.summary(1.0)["presence_changes"],
            HISTORY_WINDOW as u64 + 10
        );
    }
}
