//! One task in the policy's core: a state machine from its assignment to its end. It waits for
//! its plan, for the context prior when its method starts from one, then round after round for
//! every active robot's observation and, when the agent asks for it, for inference's `lambda`.
//! Every decision is `sarp_agent::Task`'s; this module only decides what to wait for, what to
//! send and when to give up waiting. It reads no clock: each call is given the time.

use crate::core::{JournalOp, Output};
use crate::journal::{Header, Looked, Resumed, RoundRecord};
use crate::plan::{PlanRequest, TaskMap};
use crate::round::{answer_wait_ms, checked_answer, convert, Ask, Round, PRIOR_REQUEST_ID};
use crate::{PolicyError, PolicySettings};
use nalgebra::Point3;
use sarp_agent::{build_agent, context_prior_belief, AgentInputs, AgentSpec, Method, Task};
use sarp_agent::{StepOutcome, TaskEnd};
use sarp_bus::core::{Note, Now};
use sarp_pomdp::target_search::SearchAction;
use sarp_wire::keys::Keys;
use sarp_wire::{
    Action, Command, LikelihoodKind, LikelihoodReply, Observation, Rejection, TaskEvent,
    TaskOutcome, TaskSpec,
};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

/// What reaches a task from the service's subscriptions.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Input {
    Observation(Observation),
    Reply(LikelihoodReply),
    /// The robot's liveliness token has been gone past the grace period.
    Lost(String),
}

/// What a task's calls read of the service: its settings, its method, the fleet's keys (for
/// the rejections' keys) and the graph version fusion last announced.
pub(crate) struct Env<'a> {
    pub settings: &'a PolicySettings,
    pub method: Method,
    pub keys: &'a Keys,
    pub graph_version: u64,
}

/// What a task's call says: `Some` with its outcome when the task is over.
pub(crate) type Ended = Result<Option<TaskOutcome>, PolicyError>;

/// One running task.
pub(crate) struct TaskRun {
    spec: TaskSpec,
    starts: Vec<usize>,
    /// The graph version fusion had announced when the task was assigned (before its images):
    /// the context prior is asked of a graph at least that new.
    known_version: u64,
    stage: Stage,
}

/// A task waiting for its plan: the journal it resumes, the inputs that came meanwhile.
struct Pending {
    resume: Option<(PathBuf, Resumed)>,
    queued: Vec<Input>,
}

enum Stage {
    /// The solve is under way; inputs wait in their order.
    Planning(Box<Pending>),
    /// The context prior is asked for; the task starts when it comes or its time is up.
    Prior(Box<PriorWait>),
    Running(Box<Active>),
    /// Between two stages, or over.
    Gone,
}

/// What a task starts from: its plan, its context prior, the journal it resumes, what came
/// before its agent ran.
struct Beginning {
    map: TaskMap,
    prior: Option<Vec<f64>>,
    resume: Option<(PathBuf, Resumed)>,
    meanwhile: Meanwhile,
}

/// What came while the context prior was awaited, before the agent ran.
#[derive(Default)]
struct Meanwhile {
    buffered: Vec<Observation>,
    lost: Vec<String>,
}

struct PriorWait {
    map: TaskMap,
    deadline: Now,
    buffered: Vec<Observation>,
    lost: Vec<String>,
}

/// A task whose agent runs.
struct Active {
    task: Task,
    positions: Vec<Point3<f64>>,
    /// The last command sent to each robot (by index), sent again while its observation is late.
    sent: BTreeMap<usize, Command>,
    /// Observations of later rounds, and those that came while `lambda` was awaited.
    buffered: Vec<Observation>,
    journal: bool,
    wait: Wait,
}

enum Wait {
    /// Every active robot's observation of the round.
    Observations {
        round: BTreeMap<usize, Observation>,
        deadline: Now,
        resend_at: Option<Now>,
    },
    /// Inference's `lambda` for the round in hand.
    Lambda {
        round: Round,
        request_id: u64,
        deadline: Now,
        lost: Vec<String>,
    },
}

fn ms(ms: u64) -> Duration {
    Duration::from_millis(ms)
}

impl TaskRun {
    /// A task assigned (or found in a journal), and the solve it needs first; an assignment
    /// the agent cannot run (no robots, or not one start each) is refused.
    pub fn new(
        spec: TaskSpec,
        known_version: u64,
        resume: Option<(PathBuf, Resumed)>,
    ) -> Result<(Self, PlanRequest), PolicyError> {
        let starts: Vec<usize> = spec.start_waypoints.iter().map(|&s| s as usize).collect();
        if spec.robots.is_empty() || starts.len() != spec.robots.len() {
            return Err(sarp_agent::AgentError::Robots {
                robots: spec.robots.len(),
                starts: starts.len(),
            }
            .into());
        }
        let request = PlanRequest {
            task_id: spec.task_id.clone(),
            scene: spec.scene.clone(),
            target: spec.target.clone(),
            start: starts[0],
        };
        let run = Self {
            spec,
            starts,
            known_version,
            stage: Stage::Planning(Box::new(Pending {
                resume,
                queued: Vec::new(),
            })),
        };
        Ok((run, request))
    }

    pub fn robots(&self) -> &[String] {
        &self.spec.robots
    }

    /// When the task next needs [`TaskRun::on_timer`].
    pub fn deadline(&self) -> Option<Now> {
        match &self.stage {
            Stage::Prior(p) => Some(p.deadline),
            Stage::Running(a) => match &a.wait {
                Wait::Observations {
                    deadline,
                    resend_at,
                    ..
                } => Some(resend_at.map_or(*deadline, |r| r.min(*deadline))),
                Wait::Lambda { deadline, .. } => Some(*deadline),
            },
            Stage::Planning(_) | Stage::Gone => None,
        }
    }

    /// The plan came: the task asks for its context prior, or starts.
    pub fn on_planned(
        &mut self,
        env: &Env,
        now: Now,
        map: TaskMap,
        out: &mut Vec<Output>,
    ) -> Ended {
        let Stage::Planning(pending) = std::mem::replace(&mut self.stage, Stage::Gone) else {
            return Ok(None);
        };
        let Pending { resume, queued } = *pending;
        out.push(Output::Note(Note::count("policies_used")));
        // The prior needs a graph the fleet already held when the task was assigned; on an
        // empty one the task starts from the uniform belief, as SARP does. Inference answers on
        // the graph it has when asked, which may hold the task's first images too. A resumed
        // task starts from the prior its journal holds.
        if env.method == Method::SarpPrior && resume.is_none() && self.known_version > 0 {
            let ask = Ask {
                kind: LikelihoodKind::Prior,
                request_id: PRIOR_REQUEST_ID,
                min_graph_version: self.known_version,
                images: Vec::new(),
            };
            let deadline = now + ms(self.ask(env, ask, &map.positions, out));
            self.stage = Stage::Prior(Box::new(PriorWait {
                map,
                deadline,
                buffered: Vec::new(),
                lost: Vec::new(),
            }));
        } else {
            let prior = match (&resume, env.method) {
                (Some((_, r)), Method::SarpPrior) => r.header.prior.clone(),
                _ => None,
            };
            let beginning = Beginning {
                map,
                prior,
                resume,
                meanwhile: Meanwhile::default(),
            };
            let begun = self.start(env, now, beginning, out)?;
            if begun.is_some() {
                return Ok(begun);
            }
        }
        for input in queued {
            if let Some(o) = self.on_input(env, now, input, out)? {
                return Ok(Some(o));
            }
        }
        Ok(None)
    }

    /// Publishes a likelihood request; returns how long to wait for its answer (ms).
    fn ask(&self, env: &Env, ask: Ask, positions: &[Point3<f64>], out: &mut Vec<Output>) -> u64 {
        let req = ask.request(env.settings, &self.spec, positions);
        let wait = answer_wait_ms(env.settings, &req);
        out.push(Output::Request(req));
        wait
    }

    /// The agent is built and the first round awaited; a resumed task first steps through its
    /// journal's rounds and sends their last commands again.
    fn start(&mut self, env: &Env, now: Now, beginning: Beginning, out: &mut Vec<Output>) -> Ended {
        let Beginning {
            map,
            prior,
            resume,
            meanwhile,
        } = beginning;
        let agent = self.agent_spec(env, &map, prior.as_deref(), out)?;
        // A resumed task is decided as its journal says it was; a new one as the settings say.
        let (coordination, first_look, turn_order) = match &resume {
            Some((_, r)) => (
                r.header.coordination,
                r.header.first_look,
                r.header.turn_order,
            ),
            None => (
                env.settings.coordination()?,
                env.settings.first_look()?,
                env.settings.turn_order()?,
            ),
        };
        let n = map.positions.len();
        let task = Task::new(
            build_agent(agent, n)?,
            map.plan,
            &self.starts,
            env.settings.max_rounds,
        )?
        .with_coordination(coordination)
        .with_first_look(first_look)
        .with_turn_order(turn_order);
        let mut active = Active {
            task,
            positions: map.positions,
            sent: BTreeMap::new(),
            buffered: Vec::new(),
            journal: env.settings.state_dir.is_some(),
            wait: Wait::Lambda {
                round: Round::default(),
                request_id: 0,
                deadline: now,
                lost: Vec::new(),
            },
        };
        for r in &meanwhile.lost {
            active.lose_named(&self.spec, r, out);
        }
        // What came meanwhile is the first round's (or a later one's).
        active.buffered = meanwhile.buffered;
        match resume {
            Some((path, resumed)) => {
                if let Some(o) = active.replay(&self.spec, path, &resumed, out)? {
                    return Ok(Some(o));
                }
            }
            None if active.journal => {
                let header = Header {
                    spec: self.spec.clone(),
                    prior,
                    coordination,
                    first_look,
                    turn_order,
                };
                out.push(self.journal(JournalOp::Create(Box::new(header))));
            }
            None => {}
        }
        out.push(Output::Note(Note::info(format!(
            "task {} started: {} in {}, robots {:?}",
            self.spec.task_id, self.spec.target, self.spec.scene, self.spec.robots
        ))));
        active.begin_round(env, &self.spec, now);
        self.stage = Stage::Running(Box::new(active));
        self.advance(env, now, out)
    }

    /// The agent of the task's method; SARP + context prior starts from the prior when it has
    /// one, else as SARP does.
    fn agent_spec(
        &self,
        env: &Env,
        map: &TaskMap,
        prior: Option<&[f64]>,
        out: &mut Vec<Output>,
    ) -> Result<AgentSpec, PolicyError> {
        let inputs = match (env.method, prior) {
            (Method::SarpPrior, Some(lambda0)) => {
                out.push(Output::Note(Note::count("context_priors")));
                AgentInputs::with_prior(context_prior_belief(lambda0, env.settings.prior_mix))
            }
            (Method::Predefined, _) => {
                AgentInputs::with_routes(self.starts.iter().map(|&s| (map.routes)(s)).collect())
            }
            // Their priors come from the evaluation's rules and tables, not from the bus.
            (m @ (Method::Corpp | Method::RoomType), _) => {
                return Err(PolicyError::Method(m.as_str().into()))
            }
            (Method::Sarp | Method::SarpCarryBias | Method::SarpPrior | Method::Uniform, _) => {
                AgentInputs::default()
            }
        };
        Ok(AgentSpec::of(env.method, inputs)?)
    }

    fn journal(&self, op: JournalOp) -> Output {
        Output::Journal {
            task_id: self.spec.task_id.clone(),
            op,
        }
    }

    /// One input from the service.
    pub fn on_input(&mut self, env: &Env, now: Now, input: Input, out: &mut Vec<Output>) -> Ended {
        match &mut self.stage {
            Stage::Planning(pending) => {
                pending.queued.push(input);
                Ok(None)
            }
            Stage::Prior(p) => match input {
                Input::Observation(o) => {
                    p.buffered.push(o);
                    Ok(None)
                }
                Input::Lost(r) => {
                    p.lost.push(r);
                    Ok(None)
                }
                Input::Reply(r) if r.request_id == PRIOR_REQUEST_ID => {
                    let answer = self.checked(env, r.lambda, "context prior", "uniform start", out);
                    self.prior_done(env, now, answer, out)
                }
                Input::Reply(_) => Ok(None),
            },
            Stage::Running(a) => match a.on_input(&self.spec, input, out) {
                Some(lambda) => {
                    let answer = self.checked(env, lambda, "lambda", "no bias this round", out);
                    self.lambda_done(env, now, answer, out)
                }
                None => self.advance(env, now, out),
            },
            Stage::Gone => Ok(None),
        }
    }

    /// A likelihood answer of the right length, or none (the rejection noted).
    fn checked(
        &self,
        env: &Env,
        lambda: Vec<f64>,
        what: &str,
        without: &str,
        out: &mut Vec<Output>,
    ) -> Option<Vec<f64>> {
        let n = match &self.stage {
            Stage::Prior(p) => p.map.positions.len(),
            Stage::Running(a) => a.positions.len(),
            Stage::Planning(_) | Stage::Gone => return None,
        };
        match checked_answer(lambda, n) {
            Ok(l) => Some(l),
            Err(why) => {
                let why = Rejection::invalid("lambda", format!("{what} of {why}; {without}"));
                out.push(Output::Note(Note::reject(
                    env.keys.likelihood_replies(),
                    why,
                )));
                None
            }
        }
    }

    /// The context prior came, or its time is up: the task starts.
    fn prior_done(
        &mut self,
        env: &Env,
        now: Now,
        prior: Option<Vec<f64>>,
        out: &mut Vec<Output>,
    ) -> Ended {
        let Stage::Prior(p) = std::mem::replace(&mut self.stage, Stage::Gone) else {
            return Ok(None);
        };
        let PriorWait {
            map,
            buffered,
            lost,
            ..
        } = *p;
        let beginning = Beginning {
            map,
            prior,
            resume: None,
            meanwhile: Meanwhile { buffered, lost },
        };
        self.start(env, now, beginning, out)
    }

    /// The round's `lambda` came, or its time is up: the round is stepped.
    fn lambda_done(
        &mut self,
        env: &Env,
        now: Now,
        lambda: Option<Vec<f64>>,
        out: &mut Vec<Output>,
    ) -> Ended {
        let Stage::Running(a) = &mut self.stage else {
            return Ok(None);
        };
        let Wait::Lambda { round, lost, .. } = &mut a.wait else {
            return Ok(None);
        };
        let (round, lost) = (std::mem::take(round), std::mem::take(lost));
        for r in lost {
            a.lose_named(&self.spec, &r, out);
        }
        if let Some(o) = a.step_round(&self.spec, &round, lambda, out)? {
            return Ok(Some(o));
        }
        a.begin_round(env, &self.spec, now);
        self.advance(env, now, out)
    }

    /// Rounds whose observations are all in are stepped (or their `lambda` asked for).
    fn advance(&mut self, env: &Env, now: Now, out: &mut Vec<Output>) -> Ended {
        loop {
            let Stage::Running(a) = &mut self.stage else {
                return Ok(None);
            };
            let Some(round) = a.complete_round(env, &self.spec, out) else {
                return Ok(None);
            };
            if a.task.needs_lambda(&round.observations) {
                let step = a.task.round();
                let ask = Ask {
                    kind: LikelihoodKind::Bias,
                    request_id: u64::from(step),
                    min_graph_version: env.graph_version,
                    images: round.images.clone(),
                };
                let req = ask.request(env.settings, &self.spec, &a.positions);
                let deadline = now + ms(answer_wait_ms(env.settings, &req));
                out.push(Output::Request(req));
                a.wait = Wait::Lambda {
                    round,
                    request_id: u64::from(step),
                    deadline,
                    lost: Vec::new(),
                };
                return Ok(None);
            }
            if let Some(o) = a.step_round(&self.spec, &round, None, out)? {
                return Ok(Some(o));
            }
            a.begin_round(env, &self.spec, now);
        }
    }

    /// What is due at `now`: a wait whose time is up, a command to send again.
    pub fn on_timer(&mut self, env: &Env, now: Now, out: &mut Vec<Output>) -> Ended {
        match &mut self.stage {
            Stage::Prior(p) if p.deadline <= now => {
                out.push(Output::Note(Note::warn(format!(
                    "task {}: no context prior from inference in time: uniform start",
                    self.spec.task_id
                ))));
                out.push(Output::Note(Note::count("likelihood_timeouts")));
                self.prior_done(env, now, None, out)
            }
            Stage::Running(a) => match &mut a.wait {
                Wait::Observations { deadline, .. } if *deadline <= now => {
                    a.lose_silent(&self.spec, out);
                    self.advance(env, now, out)
                }
                Wait::Observations { .. } => {
                    a.resend_due(env, &self.spec, now, out);
                    Ok(None)
                }
                Wait::Lambda {
                    deadline,
                    request_id,
                    ..
                } if *deadline <= now => {
                    out.push(Output::Note(Note::warn(format!(
                        "task {}: no lambda from inference in time for request {request_id}: no bias this round",
                        self.spec.task_id
                    ))));
                    out.push(Output::Note(Note::count("likelihood_timeouts")));
                    self.lambda_done(env, now, None, out)
                }
                Wait::Lambda { .. } => Ok(None),
            },
            Stage::Prior(_) | Stage::Planning(_) | Stage::Gone => Ok(None),
        }
    }
}

impl Active {
    /// A robot leaves the task (if it is still in it), and the fleet is told.
    fn lose(&mut self, spec: &TaskSpec, robot: usize, out: &mut Vec<Output>) {
        if !self.task.is_active(robot) {
            return;
        }
        self.task.lose(robot);
        out.push(Output::Task(TaskEvent::RobotLost {
            task_id: spec.task_id.clone(),
            robot_id: spec.robots[robot].clone(),
        }));
    }

    fn lose_named(&mut self, spec: &TaskSpec, robot: &str, out: &mut Vec<Output>) {
        if let Some(i) = spec.robots.iter().position(|x| x == robot) {
            self.lose(spec, i, out);
        }
    }

    /// The round's time is up: every active robot whose observation is missing is lost.
    fn lose_silent(&mut self, spec: &TaskSpec, out: &mut Vec<Output>) {
        let Wait::Observations { round, .. } = &self.wait else {
            return;
        };
        let missing: Vec<usize> = self
            .task
            .active_robots()
            .into_iter()
            .filter(|i| !round.contains_key(i))
            .collect();
        for i in missing {
            out.push(Output::Note(Note::warn(format!(
                "task {}, step {}: no observation of robot {} in time: robot lost",
                spec.task_id,
                self.task.round(),
                spec.robots[i]
            ))));
            self.lose(spec, i, out);
        }
    }

    /// The commands of robots whose observation is still missing, sent again when due.
    fn resend_due(&mut self, env: &Env, spec: &TaskSpec, now: Now, out: &mut Vec<Output>) {
        let step = self.task.round();
        let Wait::Observations {
            round, resend_at, ..
        } = &mut self.wait
        else {
            return;
        };
        let Some(at) = resend_at.as_mut().filter(|at| **at <= now) else {
            return;
        };
        let period = ms(env.settings.command_resend_ms.max(1));
        while *at <= now {
            *at += period;
        }
        for i in self.task.active_robots() {
            let Some(c) = self
                .sent
                .get(&i)
                .filter(|c| c.step == step && !round.contains_key(&i))
            else {
                continue;
            };
            out.push(Output::Note(Note::info(format!(
                "task {}, step {step}: no observation of robot {} yet: command sent again",
                spec.task_id, c.robot_id
            ))));
            out.push(Output::Command(c.clone()));
            out.push(Output::Note(Note::count("commands_resent")));
        }
    }

    /// A new round: what was buffered for it is taken, the rest of later rounds kept.
    fn begin_round(&mut self, env: &Env, spec: &TaskSpec, now: Now) {
        let step = self.task.round();
        let mut round = BTreeMap::new();
        let mut later = Vec::new();
        for o in self.buffered.drain(..) {
            match spec.robots.iter().position(|r| *r == o.robot_id) {
                Some(i) if o.step == step && self.task.is_active(i) => {
                    round.insert(i, o);
                }
                _ if o.step > step => later.push(o),
                _ => {}
            }
        }
        self.buffered = later;
        let s = env.settings;
        self.wait = Wait::Observations {
            round,
            deadline: now + ms(s.observation_timeout_ms),
            resend_at: (s.command_resend_ms > 0).then(|| now + ms(s.command_resend_ms)),
        };
    }

    /// An input while the task runs; `Some` with inference's answer when it is the one the
    /// round awaits.
    fn on_input(
        &mut self,
        spec: &TaskSpec,
        input: Input,
        out: &mut Vec<Output>,
    ) -> Option<Vec<f64>> {
        let step = self.task.round();
        match (&mut self.wait, input) {
            (Wait::Observations { round, .. }, Input::Observation(o)) => {
                match spec.robots.iter().position(|r| *r == o.robot_id) {
                    // The service refuses these already (`unknown_robot`).
                    None => {}
                    Some(i) if o.step == step && self.task.is_active(i) => {
                        round.insert(i, o);
                    }
                    Some(_) if o.step > step => self.buffered.push(o),
                    Some(_) => {}
                }
            }
            (Wait::Observations { round, .. }, Input::Lost(r)) => {
                if let Some(i) = spec.robots.iter().position(|x| *x == r) {
                    round.remove(&i);
                    self.lose(spec, i, out);
                }
            }
            (Wait::Observations { .. }, Input::Reply(_)) => {}
            (Wait::Lambda { request_id, .. }, Input::Reply(r)) if r.request_id == *request_id => {
                return Some(r.lambda);
            }
            (Wait::Lambda { .. }, Input::Reply(_)) => {}
            (Wait::Lambda { .. }, Input::Observation(o)) => self.buffered.push(o),
            (Wait::Lambda { lost, .. }, Input::Lost(r)) => lost.push(r),
        }
        None
    }

    /// The round in hand once every active robot's observation is in, in the agent's form;
    /// a robot whose observation cannot be true leaves the task.
    fn complete_round(
        &mut self,
        env: &Env,
        spec: &TaskSpec,
        out: &mut Vec<Output>,
    ) -> Option<Round> {
        let Wait::Observations { round, .. } = &mut self.wait else {
            return None;
        };
        if self
            .task
            .active_robots()
            .iter()
            .any(|r| !round.contains_key(r))
        {
            return None;
        }
        let taken = std::mem::take(round);
        let n = self.positions.len();
        let mut done = Round::default();
        for (i, o) in taken {
            match convert(&o, i, n) {
                Ok(ro) => done.observations.push(ro),
                Err(why) => {
                    let why =
                        Rejection::invalid(format!("observation of task {:?}", spec.task_id), why);
                    out.push(Output::Note(Note::reject(
                        env.keys.observation(&o.robot_id),
                        why,
                    )));
                    self.lose(spec, i, out);
                    continue;
                }
            }
            if let Some(seq) = o.local_graph_seq {
                done.images.push(sarp_wire::ImageRef {
                    robot_id: o.robot_id.clone(),
                    seq,
                });
            }
        }
        Some(done)
    }

    /// Steps the agent on the round: written ahead to the journal, then its commands out.
    fn step_round(
        &mut self,
        spec: &TaskSpec,
        round: &Round,
        lambda: Option<Vec<f64>>,
        out: &mut Vec<Output>,
    ) -> Ended {
        let journal = |op| Output::Journal {
            task_id: spec.task_id.clone(),
            op,
        };
        if self.journal {
            let record = RoundRecord {
                inactive: (0..spec.robots.len())
                    .filter(|&i| !self.task.is_active(i))
                    .collect(),
                observations: round.observations.iter().map(Looked::from).collect(),
                lambda: lambda.clone(),
            };
            out.push(journal(JournalOp::Round(Box::new(record))));
        }
        let stepped = self.task.step(&round.observations, lambda.as_deref())?;
        for (r, cmd) in commands(spec, &self.task, &stepped) {
            out.push(Output::Command(cmd.clone()));
            self.sent.insert(r, cmd);
        }
        let Some(end) = stepped.end else {
            return Ok(None);
        };
        Ok(Some(outcome(spec, &end)))
    }

    /// Where the policy before this one was: the journal's rounds stepped again, then their
    /// last commands sent again (a robot that executed one answers with its observation again).
    fn replay(
        &mut self,
        spec: &TaskSpec,
        path: PathBuf,
        resumed: &Resumed,
        out: &mut Vec<Output>,
    ) -> Ended {
        let journal = |op| Output::Journal {
            task_id: spec.task_id.clone(),
            op,
        };
        out.push(journal(JournalOp::Reopen(path)));
        for r in &resumed.rounds {
            for &i in &r.inactive {
                if self.task.is_active(i) {
                    self.task.lose(i);
                }
            }
            let observations: Vec<_> = r.observations.iter().map(Into::into).collect();
            let stepped = self.task.step(&observations, r.lambda.as_deref())?;
            self.sent.extend(commands(spec, &self.task, &stepped));
            if let Some(end) = stepped.end {
                return Ok(Some(outcome(spec, &end)));
            }
        }
        out.push(Output::Note(Note::Count {
            name: "rounds_replayed",
            by: resumed.rounds.len() as f64,
        }));
        out.push(Output::Note(Note::info(format!(
            "task {} resumed at round {}; its last commands go out again",
            spec.task_id,
            self.task.round()
        ))));
        for c in self.sent.values() {
            out.push(Output::Command(c.clone()));
            out.push(Output::Note(Note::count("commands_resent")));
        }
        Ok(None)
    }
}

fn to_wire(a: SearchAction) -> Action {
    match a {
        SearchAction::Go(j) => Action::Go(j as u32),
        SearchAction::Report(j) => Action::Report(j as u32),
    }
}

/// The commands of a step, by robot index.
fn commands(spec: &TaskSpec, task: &Task, out: &StepOutcome) -> Vec<(usize, Command)> {
    out.commands
        .iter()
        .map(|(r, action)| {
            let cmd = Command {
                task_id: spec.task_id.clone(),
                robot_id: spec.robots[*r].clone(),
                step: task.round(),
                action: to_wire(*action),
                belief: task.belief().acting().to_vec(),
                biased: out.biased,
            };
            (*r, cmd)
        })
        .collect()
}

fn outcome(spec: &TaskSpec, end: &TaskEnd) -> TaskOutcome {
    TaskOutcome {
        task_id: spec.task_id.clone(),
        reported_location: end.reported.map(|j| j as u32),
        total_cost: end.cost,
        steps: end.rounds,
        reason: end.reason.as_str().to_owned(),
    }
}
