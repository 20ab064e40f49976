//! One run: every core of a deployment in one thread on a virtual clock, exchanging messages
//! over a simulated network.
//!
//! Each message is what the bus carries: an envelope with its sender's sequence number on its
//! key, admitted by the receiver's own gate (`Counters::admit_with`, the services' rule: a
//! duplicate is a stale sequence number). Who receives what is the services' subscriptions:
//! the policy the tasks, observations, replies, deltas and the robots' liveliness; inference
//! the deltas and requests (and graph fusion's snapshot, which it queries); graph fusion the
//! relay's local graphs; the relay the robots' raw perception; each robot the tasks and its
//! commands; the operator the tasks, commands and observations.

use crate::check::Checker;
use crate::faults::FaultPlan;
use crate::{SimConfig, SimReport, Step};
use graph_fusion::core::FusionCore;
use inference::core::{CoreOptions, InferenceCore};
use perception_relay::core::RelayCore;
use policy::core::{JournalOp, PolicyCore};
use policy::journal::{Header, Resumed, RoundRecord};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use sarp_bus::core::Now;
use sarp_bus::service::Counters;
use sarp_bus::Received;
use sarp_sim::PlannedTask;
use sarp_system::SystemSetup;
use sarp_wire::keys::Keys;
use sarp_wire::perception::RawPerception;
use sarp_wire::{
    Command, Envelope, GraphDelta, GraphSnapshot, LikelihoodReply, LikelihoodRequest,
    LocalSceneGraph, Observation, TaskEvent, TaskOutcome, Validate,
};
use sarp_world::{Scene, SearchMap};
use sim_robot::core::RobotCore;
use std::cmp::Reverse;
use std::collections::{BTreeMap, BinaryHeap, HashMap};
use std::time::Duration;

/// A process of the deployment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Node {
    Operator,
    Policy,
    Inference,
    Fusion,
    Relay,
    Robot(usize),
}

impl Node {
    fn name(self) -> String {
        match self {
            Node::Operator => "operator".into(),
            Node::Policy => "policy".into(),
            Node::Inference => "inference".into(),
            Node::Fusion => "graph-fusion".into(),
            Node::Relay => "perception-relay".into(),
            Node::Robot(i) => format!("r{}", i + 1),
        }
    }
}

/// What a message carries.
#[derive(Debug, Clone)]
enum Body {
    Task(TaskEvent),
    Command(Command),
    Observation(Observation),
    Raw(RawPerception),
    Local(LocalSceneGraph),
    Delta(GraphDelta),
    Request(LikelihoodRequest),
    Reply(LikelihoodReply),
}

#[derive(Debug, Clone)]
struct Msg {
    from: Node,
    key: String,
    seq: u64,
    body: Body,
}

enum Kind {
    Deliver(Node, Msg),
    Timer(Node),
    /// A robot's liveliness as the policy's subscription sees it.
    Liveliness(usize, bool),
    /// A task's solve is done (the policy's solve thread).
    Planned(String, u32),
    Snapshot(Option<GraphSnapshot>),
    PolicyDown(Duration),
    PolicyUp,
    FusionDown(Duration),
    FusionUp,
    /// A process's clock jumps forward.
    ClockJump(Node, Duration),
    RobotDies(usize),
    /// The operator assigns the task (again).
    Assign,
    /// The operator checks whether it has heard nothing of the task for `TASK_QUIET`.
    Quiet,
}

struct Event {
    at: Now,
    seq: u64,
    kind: Kind,
}

impl PartialEq for Event {
    fn eq(&self, o: &Self) -> bool {
        (self.at, self.seq) == (o.at, o.seq)
    }
}
impl Eq for Event {}
impl PartialOrd for Event {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Event {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        (self.at, self.seq).cmp(&(o.at, o.seq))
    }
}

/// The operator: assigns the task and watches it by the rules of `sarp_system::drive_task`:
/// the assignment again whenever a policy's token appears, and whenever nothing of the task
/// (a command, an observation) has been heard for [`TASK_QUIET`].
struct Operator {
    ended: Option<TaskOutcome>,
    /// When it last heard of the task.
    heard: Now,
}

use sarp_system::TASK_QUIET;
/// The time a solve takes on the virtual clock.
const SOLVE_TIME: Duration = Duration::from_millis(20);
/// How long after a process goes its liveliness token is seen gone (and after it comes back,
/// seen again).
const TOKEN_LAG: Duration = Duration::from_millis(5);

pub(crate) struct Sim<'a, M: SearchMap> {
    cfg: &'a SimConfig,
    setup: &'a SystemSetup,
    planned: &'a PlannedTask,
    keys: Keys,
    now: Now,
    queue: BinaryHeap<Reverse<Event>>,
    next_event: u64,
    rng: ChaCha8Rng,
    plan: FaultPlan,
    policy: Option<PolicyCore>,
    policy_incarnation: u32,
    inference: InferenceCore,
    /// Graph fusion; `None` while it is down.
    fusion: Option<FusionCore>,
    fusion_settings: graph_fusion::FusionSettings,
    /// Graph fusion's state directory when a run restarts it (the store's files, deleted with
    /// the run).
    _fusion_state: Option<tempfile::TempDir>,
    /// The last graph version fusion published: where a restarted fusion must come back.
    published_version: u64,
    /// Each process's clock: when it (last) started, and how far it has jumped since. A core
    /// is handed its own process's time ([`Sim::local`]).
    started_at: HashMap<Node, Now>,
    jumped: HashMap<Node, Duration>,
    relay: RelayCore,
    robots: Vec<Option<RobotCore<'a, M>>>,
    counters: HashMap<Node, Counters>,
    /// Each sender's next sequence number on each key.
    seqs: HashMap<(Node, String), u64>,
    /// The last delivery time on each (sender, receiver, key): one key from one sender stays
    /// in order.
    fifo: HashMap<(Node, Node, String), Now>,
    /// When each scheduled timer is due, per node (a later event for an older deadline is
    /// stale).
    timers: HashMap<Node, Now>,
    journals: BTreeMap<String, (Header, Vec<RoundRecord>)>,
    /// The state directory's record of ended tasks (`policy::journal::ENDED`).
    ended_record: Vec<TaskOutcome>,
    operator: Operator,
    checker: Checker,
    report: SimReport,
}

impl<'a, M: SearchMap> Sim<'a, M> {
    pub fn new(
        cfg: &'a SimConfig,
        setup: &'a SystemSetup,
        planned: &'a PlannedTask,
        robots: Vec<RobotCore<'a, M>>,
        rng: ChaCha8Rng,
        plan: FaultPlan,
        step_limit: u32,
    ) -> Result<Self, crate::SimError> {
        let keys = Keys::new("simnet").expect("a valid fleet name");
        let policy = PolicyCore::new(cfg.policy.clone(), keys.clone())?;
        let inference = open_inference(setup, &keys)?;
        let (fusion, fusion_settings, fusion_state) = open_fusion(cfg)?;
        let relay = RelayCore::new(keys.clone(), setup.world.layouts().labels());
        let base = [
            Node::Operator,
            Node::Policy,
            Node::Inference,
            Node::Fusion,
            Node::Relay,
        ];
        let counters = base
            .into_iter()
            .chain((0..robots.len()).map(Node::Robot))
            .map(|n| (n, Counters::default()))
            .collect();
        Ok(Self {
            cfg,
            setup,
            planned,
            keys,
            now: Duration::ZERO,
            queue: BinaryHeap::new(),
            next_event: 0,
            rng,
            plan,
            policy: Some(policy),
            policy_incarnation: 0,
            inference,
            fusion: Some(fusion),
            fusion_settings,
            _fusion_state: fusion_state,
            published_version: 0,
            started_at: HashMap::new(),
            jumped: HashMap::new(),
            relay,
            robots: robots.into_iter().map(Some).collect(),
            counters,
            seqs: HashMap::new(),
            fifo: HashMap::new(),
            timers: HashMap::new(),
            journals: BTreeMap::new(),
            ended_record: Vec::new(),
            operator: Operator {
                ended: None,
                heard: Duration::ZERO,
            },
            checker: Checker::new(planned.spec.clone()),
            report: SimReport {
                step_limit,
                ..SimReport::new(cfg.seed, planned.spec.clone())
            },
        })
    }

    fn schedule(&mut self, at: Now, kind: Kind) {
        self.next_event += 1;
        self.queue.push(Reverse(Event {
            at,
            seq: self.next_event,
            kind,
        }));
    }

    /// The time on `node`'s own clock: since it (last) started, plus its jumps.
    fn local(&self, node: Node) -> Now {
        let start = self.started_at.get(&node).copied().unwrap_or_default();
        let jumped = self.jumped.get(&node).copied().unwrap_or_default();
        (self.now + jumped).saturating_sub(start)
    }

    /// The virtual time at which `node`'s clock reads `local`.
    fn global(&self, node: Node, local: Now) -> Now {
        let start = self.started_at.get(&node).copied().unwrap_or_default();
        let jumped = self.jumped.get(&node).copied().unwrap_or_default();
        (local + start).saturating_sub(jumped)
    }

    /// `node` (re)starts now: its clock reads zero.
    fn restart_clock(&mut self, node: Node) {
        self.started_at.insert(node, self.now);
        self.jumped.remove(&node);
    }

    fn count_fault(&mut self, kind: &'static str) {
        *self.report.faults.entry(kind).or_default() += 1;
    }

    fn trace(&mut self, line: impl FnOnce() -> String) {
        if self.cfg.trace {
            let l = format!("{:>9.3} s  {}", self.now.as_secs_f64(), line());
            self.report.trace.push(l);
        }
    }

    /// Runs until the task has ended and nothing is left to deliver, or the horizon.
    pub fn run(mut self) -> SimReport {
        self.start();
        let mut steps = 0u64;
        while let Some(Reverse(event)) = self.queue.pop() {
            if event.at > self.cfg.horizon {
                break;
            }
            self.now = event.at;
            steps += 1;
            self.handle(event.kind);
            self.checker.after_step(steps, self.now, &self.inference);
            if self.operator.ended.is_some()
                && self
                    .queue
                    .iter()
                    .all(|e| matches!(e.0.kind, Kind::Timer(_)))
            {
                break;
            }
        }
        self.report.steps = steps;
        self.report.end_time = self.now;
        self.report.outcome = self.operator.ended.clone();
        self.report.instances = self.fusion.as_ref().map(|f| f.graph().len());
        self.report.failures = self
            .checker
            .finish(self.cfg.seed, steps, self.now, &self.report);
        self.report
    }

    fn start(&mut self) {
        let plan = format!("faults {:?}", self.plan);
        self.trace(|| plan);
        let out = self.inference.join(self.local(Node::Inference));
        self.inference_outputs(out);
        for r in 0..self.robots.len() {
            self.schedule(TOKEN_LAG, Kind::Liveliness(r, true));
        }
        // Back from a cut, the operator's liveliness subscription sees the policy's token
        // appear again: `drive_task` assigns the task again.
        for (from, length) in self.plan.operator_cuts.clone() {
            self.schedule(from + length + TOKEN_LAG, Kind::Assign);
        }
        for p in self.plan.partitions.clone() {
            self.schedule(p.from + TOKEN_LAG, Kind::Liveliness(p.robot, false));
            self.schedule(
                p.from + p.length + TOKEN_LAG,
                Kind::Liveliness(p.robot, true),
            );
        }
        for (r, at) in self.plan.deaths.clone() {
            self.schedule(at, Kind::RobotDies(r));
        }
        for (at, down) in self.plan.policy_kills.clone() {
            self.schedule(at, Kind::PolicyDown(down));
        }
        for (at, down) in self.plan.fusion_kills.clone() {
            self.schedule(at, Kind::FusionDown(down));
        }
        for j in self.plan.clock_jumps.clone() {
            let node = match j.process {
                crate::faults::Process::Policy => Node::Policy,
                crate::faults::Process::Inference => Node::Inference,
                crate::faults::Process::GraphFusion => Node::Fusion,
                crate::faults::Process::Robot(r) => Node::Robot(r),
            };
            self.schedule(j.at, Kind::ClockJump(node, j.by));
        }
        self.schedule(Duration::from_millis(10), Kind::Assign);
        self.schedule(Duration::from_millis(10) + TASK_QUIET, Kind::Quiet);
    }

    fn handle(&mut self, kind: Kind) {
        match kind {
            Kind::Deliver(to, msg) => self.deliver(to, msg),
            Kind::Timer(node) => self.timer(node),
            Kind::Liveliness(r, alive) => self.liveliness(r, alive),
            Kind::Planned(task, incarnation) => self.planned_done(&task, incarnation),
            Kind::Snapshot(s) => {
                let out = self.inference.on_snapshot(self.local(Node::Inference), s);
                self.inference_outputs(out);
            }
            Kind::PolicyDown(down) => self.policy_down(down),
            Kind::PolicyUp => self.policy_up(),
            Kind::FusionDown(down) => self.fusion_down(down),
            Kind::FusionUp => self.fusion_up(),
            Kind::ClockJump(node, by) => self.clock_jump(node, by),
            Kind::RobotDies(r) => self.robot_dies(r),
            Kind::Assign => self.assign(),
            Kind::Quiet => self.quiet(),
        }
    }

    // --- the network ---------------------------------------------------------------------

    /// Whether `node`'s link is down at `at` (a partitioned or dead robot, a dead policy).
    fn cut_off(&self, node: Node, at: Now) -> bool {
        match node {
            Node::Robot(r) => {
                self.robots[r].is_none()
                    || self
                        .plan
                        .partitions
                        .iter()
                        .any(|p| p.robot == r && p.from <= at && at < p.from + p.length)
            }
            Node::Policy => self.policy.is_none(),
            Node::Fusion => self.fusion.is_none(),
            Node::Operator => self
                .plan
                .operator_cuts
                .iter()
                .any(|&(from, length)| from <= at && at < from + length),
            _ => false,
        }
    }

    fn subscribers(&self, body: &Body) -> Vec<Node> {
        let robots = (0..self.robots.len()).map(Node::Robot);
        match body {
            Body::Task(_) => {
                let mut v = vec![Node::Policy, Node::Operator];
                v.extend(robots);
                v
            }
            Body::Command(c) => {
                let mut v = vec![Node::Operator];
                if let Some(i) = self
                    .planned
                    .spec
                    .robots
                    .iter()
                    .position(|r| *r == c.robot_id)
                {
                    v.push(Node::Robot(i));
                }
                v
            }
            Body::Observation(_) => vec![Node::Policy, Node::Operator],
            Body::Raw(_) => vec![Node::Relay],
            Body::Local(_) => vec![Node::Fusion],
            Body::Delta(_) => vec![Node::Inference, Node::Policy],
            Body::Request(_) => vec![Node::Inference],
            Body::Reply(_) => vec![Node::Policy],
        }
    }

    /// Publishes `body` on `key` from `from`: each subscriber gets it after its link's delay,
    /// in order with what the sender put on that key before; nothing while either end is cut
    /// off; sometimes twice.
    fn publish(&mut self, from: Node, key: String, body: Body) {
        if self.cut_off(from, self.now) {
            self.count_fault("lost");
            self.trace(|| format!("{} -x {key}: sender cut off", from.name()));
            return;
        }
        let seq = self.seqs.entry((from, key.clone())).or_insert(0);
        let msg = Msg {
            from,
            key,
            seq: *seq,
            body,
        };
        *seq += 1;
        for to in self.subscribers(&msg.body) {
            if to == from {
                continue;
            }
            let copies = if self.plan.duplicate_p > 0.0 && self.rng.gen_bool(self.plan.duplicate_p)
            {
                self.count_fault("duplicated");
                2
            } else {
                1
            };
            for _ in 0..copies {
                let delay = if self.plan.max_delay_ms > 0 {
                    Duration::from_micros(self.rng.gen_range(100..=self.plan.max_delay_ms * 1_000))
                } else {
                    Duration::from_millis(1)
                };
                let link = (from, to, msg.key.clone());
                let at = (self.now + delay).max(self.fifo.get(&link).copied().unwrap_or_default());
                self.fifo.insert(link, at);
                self.schedule(at, Kind::Deliver(to, msg.clone()));
            }
        }
    }

    fn received<B>(msg: &Msg, body: B) -> Received<B> {
        Received {
            key: msg.key.clone(),
            envelope: Envelope::new(msg.from.name(), msg.seq, 0, body),
        }
    }

    /// Admits a message at `to` as its service does; `None` when refused.
    fn admit<B: Validate>(
        &self,
        to: Node,
        msg: &Msg,
        body: B,
        check: impl FnOnce(&Received<B>) -> Result<(), sarp_wire::Rejection>,
    ) -> Option<B> {
        let counters = &self.counters[&to];
        counters
            .admit_with(Ok(Self::received(msg, body)), check)
            .map(|r| r.envelope.body)
    }

    fn deliver(&mut self, to: Node, msg: Msg) {
        if self.cut_off(to, self.now) {
            self.count_fault("lost");
            self.trace(|| {
                format!(
                    "{} -x {} {}: receiver cut off",
                    msg.from.name(),
                    to.name(),
                    msg.key
                )
            });
            return;
        }
        self.report.deliveries += 1;
        self.trace(|| {
            format!(
                "{} -> {} {} #{}",
                msg.from.name(),
                to.name(),
                msg.key,
                msg.seq
            )
        });
        match to {
            Node::Operator => self.operator_gets(&msg),
            Node::Policy => self.policy_gets(msg),
            Node::Inference => self.inference_gets(msg),
            Node::Fusion => self.fusion_gets(msg),
            Node::Relay => self.relay_gets(msg),
            Node::Robot(r) => self.robot_gets(r, msg),
        }
        self.arm(to);
    }

    /// Schedules `node`'s next timer, if it has a new one.
    fn arm(&mut self, node: Node) {
        let deadline = match node {
            Node::Policy => self.policy.as_ref().and_then(PolicyCore::next_deadline),
            Node::Inference => self.inference.next_deadline(),
            Node::Robot(r) => self.robots[r].as_ref().and_then(RobotCore::next_deadline),
            _ => None,
        };
        let Some(at) = deadline.map(|local| self.global(node, local)) else {
            return;
        };
        if self.timers.get(&node) == Some(&at) {
            return;
        }
        self.timers.insert(node, at);
        self.schedule(at.max(self.now), Kind::Timer(node));
    }

    fn timer(&mut self, node: Node) {
        if self.timers.get(&node).is_some_and(|&at| at > self.now) {
            return;
        }
        let now = self.local(node);
        self.timers.remove(&node);
        match node {
            Node::Policy => {
                if let Some(p) = self.policy.as_mut() {
                    let out = p.on_timer(now);
                    self.policy_outputs(out);
                }
            }
            Node::Inference => {
                let mut out = self.inference.on_timer(now);
                out.extend(self.inference.answer_ready(now));
                self.inference_outputs(out);
            }
            Node::Robot(r) => {
                if let Some(robot) = self.robots[r].as_mut() {
                    let out = robot.on_timer(now);
                    self.robot_outputs(r, out);
                }
            }
            _ => {}
        }
        self.arm(node);
    }

    // --- the nodes -----------------------------------------------------------------------

    fn operator_gets(&mut self, msg: &Msg) {
        match &msg.body {
            Body::Task(TaskEvent::Ended(o)) if o.task_id == self.planned.spec.task_id => {
                self.checker.ended(o);
                if self.operator.ended.is_none() {
                    self.report.ended_at = Some(self.now);
                }
                self.operator.ended.get_or_insert_with(|| o.clone());
            }
            Body::Command(c) if c.task_id == self.planned.spec.task_id => {
                self.operator.heard = self.now;
                self.report.record_command(c);
            }
            Body::Observation(o) if o.task_id == self.planned.spec.task_id => {
                self.operator.heard = self.now;
                self.report.record_observation(o);
            }
            _ => {}
        }
    }

    fn assign(&mut self) {
        if self.operator.ended.is_some() {
            return;
        }
        let event = TaskEvent::Assigned(self.planned.spec.clone());
        self.publish(Node::Operator, self.keys.tasks(), Body::Task(event));
    }

    fn quiet(&mut self) {
        if self.operator.ended.is_some() {
            return;
        }
        let due = self.operator.heard + TASK_QUIET;
        if self.now >= due {
            self.operator.heard = self.now;
            self.assign();
            self.schedule(self.now + TASK_QUIET, Kind::Quiet);
        } else {
            self.schedule(due, Kind::Quiet);
        }
    }

    fn policy_gets(&mut self, msg: Msg) {
        let now = self.local(Node::Policy);
        let Some(policy) = self.policy.as_ref() else {
            return;
        };
        let out = match msg.body.clone() {
            Body::Task(e) => self
                .admit(Node::Policy, &msg, e, |_| Ok(()))
                .map(|e| self.policy.as_mut().expect("up").on_task_event(now, e)),
            Body::Observation(o) => {
                let check = |r: &Received<Observation>| policy.check_observation(&r.envelope.body);
                self.admit(Node::Policy, &msg, o, check)
                    .map(|o| self.policy.as_mut().expect("up").on_observation(now, o))
            }
            Body::Reply(r) => self
                .admit(Node::Policy, &msg, r, |_| Ok(()))
                .map(|r| self.policy.as_mut().expect("up").on_reply(now, r)),
            Body::Delta(d) => {
                if let Some(d) = self.admit(Node::Policy, &msg, d, |_| Ok(())) {
                    self.policy.as_mut().expect("up").on_delta(now, &d);
                }
                None
            }
            _ => None,
        };
        if let Some(out) = out {
            self.policy_outputs(out);
        }
    }

    fn policy_outputs(&mut self, out: Vec<policy::core::Output>) {
        use policy::core::Output;
        for o in out {
            match o {
                Output::Command(c) => {
                    self.checker.command(&c, self.policy_incarnation);
                    self.publish(
                        Node::Policy,
                        self.keys.command(&c.robot_id),
                        Body::Command(c),
                    );
                }
                Output::Task(e) => self.publish(Node::Policy, self.keys.tasks(), Body::Task(e)),
                Output::Request(r) => self.publish(
                    Node::Policy,
                    self.keys.likelihood_requests(),
                    Body::Request(r),
                ),
                Output::Solve(req) => {
                    self.checker.solve(&req.task_id, self.policy_incarnation);
                    self.schedule(
                        self.now + SOLVE_TIME,
                        Kind::Planned(req.task_id, self.policy_incarnation),
                    );
                }
                Output::Journal { task_id, op } => self.journal(task_id, op),
                Output::Note(n) => n.record(&self.counters[&Node::Policy]),
            }
        }
    }

    /// The policy's journal, kept as its state directory would keep it.
    fn journal(&mut self, task: String, op: JournalOp) {
        match op {
            JournalOp::Create(h) => {
                self.journals.insert(task, (*h, Vec::new()));
            }
            JournalOp::Reopen(_) => {}
            JournalOp::Round(r) => {
                if let Some((_, rounds)) = self.journals.get_mut(&task) {
                    rounds.push(*r);
                }
            }
            JournalOp::Finish(o) => {
                self.ended_record.push(*o);
                self.journals.remove(&task);
            }
        }
    }

    fn planned_done(&mut self, task: &str, incarnation: u32) {
        if incarnation != self.policy_incarnation {
            return;
        }
        let request = policy::plan::PlanRequest {
            task_id: task.to_owned(),
            scene: self.planned.spec.scene.clone(),
            target: self.planned.spec.target.clone(),
            start: self
                .planned
                .spec
                .start_waypoints
                .first()
                .copied()
                .unwrap_or(0) as usize,
        };
        let maps = policy::Maps {
            world: self.setup.world.clone(),
            planner: self.setup.planner.clone(),
        };
        let solved = request.solve(&maps);
        let now = self.local(Node::Policy);
        let Some(p) = self.policy.as_mut() else {
            return;
        };
        let out = p.on_planned(now, task, solved);
        self.policy_outputs(out);
        self.arm(Node::Policy);
    }

    fn policy_down(&mut self, down: Duration) {
        if self.policy.take().is_some() {
            self.count_fault("policy_killed");
            self.trace(|| format!("policy killed, down for {} ms", down.as_millis()));
            self.timers.remove(&Node::Policy);
            self.schedule(self.now + down, Kind::PolicyUp);
        }
    }

    fn policy_up(&mut self) {
        let Ok(mut core) = PolicyCore::new(self.cfg.policy.clone(), self.keys.clone()) else {
            return;
        };
        self.policy_incarnation += 1;
        self.restart_clock(Node::Policy);
        let now = self.local(Node::Policy);
        self.counters.insert(Node::Policy, Counters::default());
        self.trace(|| "policy restarted".into());
        core.remember_ended(self.ended_record.clone());
        let mut out = Vec::new();
        for (task, (header, rounds)) in self.journals.clone() {
            let resumed = Resumed {
                header,
                rounds,
                cut_bytes: 0,
            };
            self.checker.resumed(&task, self.policy_incarnation);
            out.extend(core.resume(now, format!("{task}.task.jsonl").into(), resumed));
        }
        // Its liveliness subscription's history: the robots whose token is up now.
        for r in 0..self.robots.len() {
            if !self.cut_off(Node::Robot(r), self.now) {
                out.extend(core.on_liveliness(now, &self.planned.spec.robots[r], true));
            }
        }
        self.policy = Some(core);
        self.policy_outputs(out);
        // The operator's rule: a policy's token appearing is a reason to assign again.
        self.schedule(self.now + TOKEN_LAG, Kind::Assign);
        self.arm(Node::Policy);
    }

    fn liveliness(&mut self, r: usize, alive: bool) {
        if alive && self.robots[r].is_none() {
            return;
        }
        let now = self.local(Node::Policy);
        let robot = self.planned.spec.robots[r].clone();
        self.trace(|| format!("token of {robot} {}", if alive { "up" } else { "gone" }));
        let Some(p) = self.policy.as_mut() else {
            return;
        };
        let out = p.on_liveliness(now, &robot, alive);
        self.policy_outputs(out);
        self.arm(Node::Policy);
    }

    fn robot_dies(&mut self, r: usize) {
        if self.robots[r].take().is_some() {
            self.count_fault("robot_died");
            self.timers.remove(&Node::Robot(r));
            self.schedule(self.now + TOKEN_LAG, Kind::Liveliness(r, false));
        }
    }

    fn inference_gets(&mut self, msg: Msg) {
        let now = self.local(Node::Inference);
        let mut out = match msg.body.clone() {
            Body::Delta(d) => match self.admit(Node::Inference, &msg, d, |_| Ok(())) {
                Some(d) => self.inference.on_delta(now, &msg.key, d),
                None => Vec::new(),
            },
            Body::Request(r) => {
                let check = |_: &Received<LikelihoodRequest>| self.inference.admits_request();
                match self.admit(Node::Inference, &msg, r, check) {
                    Some(r) => self.inference.on_request(now, msg.key.clone(), r),
                    None => Vec::new(),
                }
            }
            _ => Vec::new(),
        };
        out.extend(self.inference.answer_ready(now));
        self.inference_outputs(out);
    }

    fn inference_outputs(&mut self, out: Vec<inference::core::Output>) {
        use inference::core::Output;
        for o in out {
            match o {
                Output::QuerySnapshot => {
                    // A query to graph fusion and its answer, a link's delay each way.
                    // A fusion that is down answers nothing (the query times out empty).
                    let (now, key) = (self.local(Node::Fusion), self.keys.graph_snapshot());
                    let out = match self.fusion.as_mut() {
                        Some(f) => f.on_snapshot_query(now, &key),
                        None => Vec::new(),
                    };
                    let snapshot = out.into_iter().find_map(|o| match o {
                        graph_fusion::core::Output::SnapshotReply(s) => Some(s),
                        _ => None,
                    });
                    self.schedule(
                        self.now + Duration::from_millis(2),
                        Kind::Snapshot(snapshot),
                    );
                }
                Output::Reply(r) => self.publish(
                    Node::Inference,
                    self.keys.likelihood_replies(),
                    Body::Reply(r),
                ),
                Output::Figures { .. } => {}
                Output::Note(n) => n.record(&self.counters[&Node::Inference]),
            }
        }
        self.arm(Node::Inference);
    }

    fn fusion_gets(&mut self, msg: Msg) {
        let Body::Local(g) = msg.body.clone() else {
            return;
        };
        let Some(g) = self.admit(Node::Fusion, &msg, g, |_| Ok(())) else {
            return;
        };
        let now = self.local(Node::Fusion);
        let Some(fusion) = self.fusion.as_mut() else {
            return;
        };
        let out = match fusion.on_perception(now, &msg.key, &g) {
            Ok(out) => out,
            Err(e) => {
                self.report.errors.push(format!("graph fusion: {e}"));
                return;
            }
        };
        if out
            .iter()
            .any(|o| matches!(o, graph_fusion::core::Output::Delta(_)))
        {
            self.report.fused.push((g.robot_id.clone(), g.seq));
        }
        self.fusion_outputs(out);
    }

    fn fusion_outputs(&mut self, out: Vec<graph_fusion::core::Output>) {
        for o in out {
            match o {
                graph_fusion::core::Output::Delta(d) | graph_fusion::core::Output::Announce(d) => {
                    self.published_version = self.published_version.max(d.version);
                    self.publish(Node::Fusion, self.keys.graph_delta(), Body::Delta(d))
                }
                graph_fusion::core::Output::Note(n) => n.record(&self.counters[&Node::Fusion]),
                _ => {}
            }
        }
    }

    fn fusion_down(&mut self, down: Duration) {
        if self.fusion.take().is_some() {
            self.count_fault("fusion_killed");
            self.trace(|| format!("graph fusion killed, down for {} ms", down.as_millis()));
            self.schedule(self.now + down, Kind::FusionUp);
        }
    }

    /// Graph fusion restarted from its state directory: it must come back at the last version
    /// it published, and announces it.
    fn fusion_up(&mut self) {
        let (mut core, out) = match FusionCore::open(&self.fusion_settings) {
            Ok(opened) => opened,
            Err(e) => {
                self.report
                    .errors
                    .push(format!("graph fusion's restart: {e}"));
                return;
            }
        };
        self.restart_clock(Node::Fusion);
        self.counters.insert(Node::Fusion, Counters::default());
        let version = core.graph().version();
        self.trace(|| format!("graph fusion restarted at version {version}"));
        self.checker
            .fusion_restarted(version, self.published_version);
        let mut out = out;
        out.extend(core.start(self.local(Node::Fusion)));
        self.fusion = Some(core);
        self.fusion_outputs(out);
    }

    /// `node`'s clock jumps forward by `by`: its deadlines come sooner.
    fn clock_jump(&mut self, node: Node, by: Duration) {
        self.count_fault("clock_jumped");
        self.trace(|| format!("the clock of {} jumps {} ms", node.name(), by.as_millis()));
        *self.jumped.entry(node).or_default() += by;
        self.timers.remove(&node);
        self.arm(node);
    }

    fn relay_gets(&mut self, msg: Msg) {
        let Body::Raw(raw) = &msg.body else { return };
        let bytes = sarp_wire::codec::encode(raw);
        // As the simulated robot sends it: bincode, the octet-stream MIME type.
        let mime = "application/octet-stream";
        let now = self.local(Node::Relay);
        for o in self.relay.on_raw(now, &msg.key, mime, &bytes) {
            match o {
                perception_relay::core::Output::Forward { key, graph } => {
                    self.publish(Node::Relay, key, Body::Local(graph))
                }
                perception_relay::core::Output::Note(n) => n.record(&self.counters[&Node::Relay]),
            }
        }
    }

    fn robot_gets(&mut self, r: usize, msg: Msg) {
        let now = self.local(Node::Robot(r));
        let node = Node::Robot(r);
        let Some(robot) = self.robots[r].as_ref() else {
            return;
        };
        let out = match msg.body.clone() {
            Body::Task(e) => self.admit(node, &msg, e, |_| Ok(())).map(|e| {
                self.robots[r]
                    .as_mut()
                    .expect("alive")
                    .on_task_event(now, &msg.key, &e)
            }),
            Body::Command(c) => {
                let check = |x: &Received<Command>| robot.check_command(&x.envelope.body);
                self.admit(node, &msg, c, check).map(|c| {
                    self.robots[r]
                        .as_mut()
                        .expect("alive")
                        .on_command(now, &msg.key, &c)
                })
            }
            _ => None,
        };
        if let Some(out) = out {
            self.robot_outputs(r, out);
        }
    }

    fn robot_outputs(&mut self, r: usize, out: Vec<sim_robot::core::Output>) {
        use sim_robot::core::Output;
        let id = self.planned.spec.robots[r].clone();
        for o in out {
            match o {
                Output::Perception(p) => {
                    self.publish(Node::Robot(r), self.keys.perception_raw(&id), Body::Raw(p))
                }
                Output::Observation(o) => {
                    self.checker.observation(&o);
                    self.publish(
                        Node::Robot(r),
                        self.keys.observation(&id),
                        Body::Observation(o),
                    )
                }
                Output::Note(n) => n.record(&self.counters[&Node::Robot(r)]),
            }
        }
    }
}

/// Inference with the service's default settings.
fn open_inference(setup: &SystemSetup, keys: &Keys) -> Result<InferenceCore, crate::SimError> {
    let settings = inference::InferenceSettings::default();
    Ok(InferenceCore::new(CoreOptions {
        datasets: setup.datasets.clone(),
        context: settings.context().map_err(crate::SimError::Settings)?,
        request_timeout: Duration::from_millis(settings.request_timeout_ms),
        snapshot_key: keys.graph_snapshot(),
    })?)
}

/// Graph fusion with the service's default settings, and a state directory only when the run
/// restarts it: the store's files are the one I/O of a run.
fn open_fusion(
    cfg: &SimConfig,
) -> Result<
    (
        FusionCore,
        graph_fusion::FusionSettings,
        Option<tempfile::TempDir>,
    ),
    crate::SimError,
> {
    let state = if cfg.faults.fusion_restart {
        let dir = tempfile::tempdir()
            .map_err(|e| crate::SimError::Trial(format!("a state directory: {e}")))?;
        Some(dir)
    } else {
        None
    };
    let settings = graph_fusion::FusionSettings {
        state_dir: state.as_ref().map(|d| d.path().to_owned()),
        ..Default::default()
    };
    let (fusion, _) = FusionCore::open(&settings)?;
    Ok((fusion, settings, state))
}

/// The simulated robots of a planned task, on its map, seeing its scenes.
pub(crate) fn robot_cores<'a, M: SearchMap>(
    sim: &'a sim_robot::SimWorld,
    setup: &SystemSetup,
    planned: &PlannedTask,
    scenes: &'a [Scene],
    map: &'a M,
) -> Vec<RobotCore<'a, M>> {
    planned
        .spec
        .robots
        .iter()
        .map(|id| {
            let (_, settings) = sarp_system::sim_robot_of(setup, planned, id);
            RobotCore::new(sim, &settings, scenes.iter().collect(), map)
        })
        .collect()
}

impl SimReport {
    fn new(seed: u64, spec: sarp_wire::TaskSpec) -> Self {
        Self {
            seed,
            spec,
            outcome: None,
            steps_decided: BTreeMap::new(),
            observed: BTreeMap::new(),
            faults: BTreeMap::new(),
            plan: FaultPlan::default(),
            failures: Vec::new(),
            errors: Vec::new(),
            trace: Vec::new(),
            deliveries: 0,
            steps: 0,
            end_time: Duration::ZERO,
            ended_at: None,
            step_limit: 0,
            instances: None,
            fused: Vec::new(),
            against_clean: None,
        }
    }

    fn record_command(&mut self, c: &Command) {
        let i = self.spec.robots.iter().position(|r| *r == c.robot_id);
        if let Some(i) = i {
            self.steps_decided.entry((c.step, i)).or_insert(Step {
                action: c.action,
                biased: c.biased,
            });
        }
    }

    fn record_observation(&mut self, o: &Observation) {
        let i = self.spec.robots.iter().position(|r| *r == o.robot_id);
        if let Some(i) = i {
            self.observed.entry((o.step, i)).or_insert(o.waypoint);
        }
    }
}
