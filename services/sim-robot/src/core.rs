//! The simulated robot's decisions, without I/O: [`RobotCore`] takes the time and one event (a
//! task event, a command, its timer) and returns what to publish and what to count
//! ([`Output`]). It owns the robot's protocol state: the task it is in and its `SimRobot`, the
//! step it last executed and what it said then, the tasks it saw end.
//!
//! A move takes `move_ms`: a `Go` sets a pending move due `move_ms` later
//! ([`RobotCore::next_deadline`]), and [`RobotCore::on_timer`] at that time executes it. The
//! robot does one thing at a time, as one that is driving does: an event that comes while a
//! move is pending waits in the core's queue, and is handled, in the order it came, once the
//! move is done (a `Go` among them starts the next move, and what came after it waits for that
//! one). Any entry point first completes a move whose time has come, so an adapter that hands
//! in an event before the timer it was due to fire still gets the move's answer first.

use crate::{SimRobotSettings, SimWorld};
use sarp_bus::core::{Note, Now};
use sarp_sim::{robot_seed, Motion, SimRobot};
use sarp_wire::perception::RawPerception;
use sarp_wire::{Action, Command, Observation, Rejection, TargetObservation, TaskEvent, TaskSpec};
use sarp_world::{DetectorModel, Scene, SearchMap};
use std::collections::VecDeque;
use std::time::Duration;

/// How many ended task ids a robot remembers (an assignment of one is ignored).
const ENDED_TASKS_KEPT: usize = 64;

/// What the adapter does for the core.
#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    /// Publish on the robot's raw perception key (bincode).
    Perception(RawPerception),
    /// Publish on the robot's observation key.
    Observation(Observation),
    /// Count or log ([`Note::record`]).
    Note(Note),
}

/// A `Go` being driven: executed at `at`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct PendingMove {
    at: Now,
    to: u32,
    step: u32,
    action: Action,
}

/// An event that came while a move was pending, with the key it came on (for a rejection).
#[derive(Debug, Clone)]
enum Queued {
    Task(String, TaskEvent),
    Command(String, Command),
}

/// One simulated robot's protocol state on `map` (a floor plan's waypoints or a building's
/// locations), seeing `scenes` (one per room of the map).
pub struct RobotCore<'a, M: SearchMap> {
    id: String,
    floor_plan: String,
    move_time: Duration,
    detector: &'a DetectorModel,
    scenes: Vec<&'a Scene>,
    map: &'a M,
    motion: Motion,
    current: Option<(TaskSpec, SimRobot<'a, M>)>,
    last_step: u32,
    /// What it last said, for a command (or, before any, an assignment) that comes again.
    last_observation: Option<Observation>,
    /// The tasks it saw end (bounded): an assignment of one that comes again (its sender
    /// missed the end, which went while the router was down) is not a task to start again.
    ended: VecDeque<String>,
    pending: Option<PendingMove>,
    /// Events that came during the pending move; empty whenever no move is pending.
    queued: VecDeque<Queued>,
}

impl<'a, M: SearchMap> RobotCore<'a, M> {
    /// A robot in no task yet.
    pub fn new(
        sim: &'a SimWorld,
        settings: &SimRobotSettings,
        scenes: Vec<&'a Scene>,
        map: &'a M,
    ) -> Self {
        Self {
            id: settings.robot_id.clone(),
            floor_plan: settings.floor_plan.clone(),
            move_time: Duration::from_millis(settings.move_ms),
            detector: &sim.detector,
            scenes,
            map,
            // Motion and costs depend on the map only (not on the target's rates).
            motion: Motion::of(&sim.model.params(map, (1, 1), 0)),
            current: None,
            last_step: 0,
            last_observation: None,
            ended: VecDeque::new(),
            pending: None,
            queued: VecDeque::new(),
        }
    }

    /// The task the robot is in, if any.
    pub fn task_id(&self) -> Option<&str> {
        self.current.as_ref().map(|(s, _)| s.task_id.as_str())
    }

    /// When the adapter must call [`RobotCore::on_timer`]: the pending move's time.
    pub fn next_deadline(&self) -> Option<Now> {
        self.pending.map(|m| m.at)
    }

    /// The check of a command that needs the robot's state, for `Counters::admit_with`: a
    /// command of another task (or of none), of a step it has moved past, or to a waypoint
    /// outside its map. A command of a task it saw end is no fault of anyone's (the end and
    /// the task's last command travel on different keys, and the end may come first): it
    /// passes, and [`RobotCore::on_command`] counts it. While a move is pending, the events
    /// queued before the command may change the task and the step, so only the waypoint is
    /// checked here (of a task not seen end); the rest when the command's turn comes.
    pub fn check_command(&self, cmd: &Command) -> Result<(), Rejection> {
        if self.pending.is_none() {
            self.check(cmd)
        } else if self.ended.contains(&cmd.task_id) {
            Ok(())
        } else {
            self.check_waypoint(cmd)
        }
    }

    /// A task event (after the bus's own checks).
    pub fn on_task_event(&mut self, now: Now, key: &str, event: &TaskEvent) -> Vec<Output> {
        let mut out = self.on_timer(now);
        if self.pending.is_some() {
            self.queued
                .push_back(Queued::Task(key.to_owned(), event.clone()));
        } else {
            out.extend(self.task_event(key, event));
        }
        out
    }

    /// A command (after the bus's checks and [`RobotCore::check_command`]).
    pub fn on_command(&mut self, now: Now, key: &str, cmd: &Command) -> Vec<Output> {
        let mut out = self.on_timer(now);
        if self.pending.is_some() {
            self.queued
                .push_back(Queued::Command(key.to_owned(), cmd.clone()));
        } else {
            out.extend(self.command(now, key, cmd));
        }
        out
    }

    /// The time is `now`: a pending move whose time has come is executed, then the events that
    /// waited for it are handled (until one starts another move).
    pub fn on_timer(&mut self, now: Now) -> Vec<Output> {
        let mut out = Vec::new();
        while let Some(m) = self.pending.filter(|m| m.at <= now) {
            self.pending = None;
            out.extend(self.execute(m));
            while self.pending.is_none() {
                let Some(event) = self.queued.pop_front() else {
                    break;
                };
                out.extend(match event {
                    Queued::Task(key, e) => self.task_event(&key, &e),
                    Queued::Command(key, c) => self.command(now, &key, &c),
                });
            }
        }
        out
    }

    fn task_event(&mut self, key: &str, event: &TaskEvent) -> Vec<Output> {
        match event {
            TaskEvent::Assigned(spec) => self.assigned(key, spec),
            TaskEvent::Ended(outcome) => {
                self.ended_task(&outcome.task_id);
                Vec::new()
            }
            TaskEvent::RobotLost { .. } => Vec::new(),
        }
    }

    /// A task assignment: start the task where its spec puts the robot and say what it sees
    /// there (step 0), unless it does not name the robot, is one it saw end, is the one it is
    /// in (sent again), or is in another floor plan.
    fn assigned(&mut self, key: &str, spec: &TaskSpec) -> Vec<Output> {
        let Some(index) = spec.robots.iter().position(|r| *r == self.id) else {
            return Vec::new();
        };
        if self.ended.contains(&spec.task_id) {
            return vec![count("assignments_of_ended_tasks")];
        }
        if self.task_id() == Some(spec.task_id.as_str()) {
            return self.assigned_again();
        }
        if spec.scene != self.floor_plan {
            return vec![Output::Note(Note::warn(format!(
                "task {:?} is in another floor plan ({:?}); ignored",
                spec.task_id, spec.scene
            )))];
        }
        let start = spec.start_waypoints.get(index).copied().unwrap_or(0) as usize;
        let seed = robot_seed(spec.seed, index);
        let robot = SimRobot::in_rooms(
            self.detector,
            self.scenes.clone(),
            self.map,
            &self.id,
            &spec.target,
            start,
            seed,
            self.motion,
        );
        let mut robot = match robot {
            Ok(r) => r,
            Err(e) => {
                let why = Rejection::invalid(format!("task {:?}", spec.task_id), e);
                return vec![Output::Note(Note::reject(key, why))];
            }
        };
        let out = self.step_outputs(&mut robot, &spec.task_id, 0, None, 0.0);
        self.last_step = 0;
        self.current = Some((spec.clone(), robot));
        out
    }

    /// The assignment of its task sent again: no policy decided on the task yet (it was down
    /// when the first one came). Before any command, say again what it saw where it stands;
    /// after one, nothing changes.
    fn assigned_again(&self) -> Vec<Output> {
        match &self.last_observation {
            Some(o) if self.last_step == 0 => {
                vec![Output::Observation(o.clone()), count("observations_resent")]
            }
            _ => Vec::new(),
        }
    }

    /// A task ended: remember it (bounded) and, if it is the robot's, leave it.
    fn ended_task(&mut self, task_id: &str) {
        if !self.ended.iter().any(|t| t == task_id) {
            self.ended.push_back(task_id.to_owned());
            if self.ended.len() > ENDED_TASKS_KEPT {
                self.ended.pop_front();
            }
        }
        if self.task_id() == Some(task_id) {
            self.current = None;
            self.last_observation = None;
        }
    }

    /// A command whose turn has come: executed, answered again, or counted.
    fn command(&mut self, now: Now, key: &str, cmd: &Command) -> Vec<Output> {
        if let Err(why) = self.check(cmd) {
            return vec![Output::Note(Note::reject(key, why))];
        }
        if self.task_id() != Some(cmd.task_id.as_str()) {
            return vec![count("commands_of_ended_tasks")];
        }
        if cmd.step == self.last_step {
            return self.commanded_again(key, cmd);
        }
        self.last_step = cmd.step;
        let Action::Go(to) = cmd.action else {
            return Vec::new();
        };
        let m = PendingMove {
            at: now + self.move_time,
            to,
            step: cmd.step,
            action: cmd.action,
        };
        if self.move_time.is_zero() {
            self.execute(m)
        } else {
            self.pending = Some(m);
            Vec::new()
        }
    }

    /// The command it already executed, sent again: the policy did not get the observation
    /// (lost while a router was down). The robot stays where the command took it and says
    /// again what it saw there.
    fn commanded_again(&self, key: &str, cmd: &Command) -> Vec<Output> {
        match self
            .last_observation
            .as_ref()
            .filter(|o| o.step == cmd.step)
        {
            Some(o) => vec![Output::Observation(o.clone()), count("observations_resent")],
            None => {
                let why = Rejection::StaleStep {
                    step: cmd.step,
                    last: self.last_step,
                };
                vec![Output::Note(Note::reject(key, why))]
            }
        }
    }

    /// Drives to the move's waypoint and says what it sees there.
    fn execute(&mut self, m: PendingMove) -> Vec<Output> {
        let Some((spec, mut robot)) = self.current.take() else {
            return Vec::new();
        };
        let cost = robot.go(m.to as usize).cost;
        let out = self.step_outputs(&mut robot, &spec.task_id, m.step, Some(m.action), cost);
        self.current = Some((spec, robot));
        out
    }

    /// An image where `robot` stands and the observation of `step` it makes (remembered as
    /// the last one).
    fn step_outputs(
        &mut self,
        robot: &mut SimRobot<'a, M>,
        task: &str,
        step: u32,
        action: Option<Action>,
        cost: f64,
    ) -> Vec<Output> {
        let g = robot.look();
        let obs = Observation {
            task_id: task.to_owned(),
            robot_id: robot.id().to_owned(),
            step,
            action,
            observation: if robot.detected(&g) {
                TargetObservation::Detected
            } else {
                TargetObservation::NotDetected
            },
            waypoint: robot.at() as u32,
            pose: g.pose,
            cost,
            local_graph_seq: Some(g.seq),
        };
        self.last_observation = Some(obs.clone());
        vec![
            Output::Perception(RawPerception::from_local(&g)),
            Output::Observation(obs),
        ]
    }

    /// [`RobotCore::check_command`] on the robot's state as it is.
    fn check(&self, cmd: &Command) -> Result<(), Rejection> {
        if self.task_id() != Some(cmd.task_id.as_str()) {
            if self.ended.contains(&cmd.task_id) {
                return Ok(());
            }
            return Err(Rejection::UnknownTask(cmd.task_id.clone()));
        }
        if cmd.step < self.last_step {
            return Err(Rejection::StaleStep {
                step: cmd.step,
                last: self.last_step,
            });
        }
        self.check_waypoint(cmd)
    }

    /// A command to a waypoint outside the map.
    fn check_waypoint(&self, cmd: &Command) -> Result<(), Rejection> {
        match cmd.action {
            Action::Go(j) | Action::Report(j) if j as usize >= self.map.len() => {
                Err(Rejection::invalid(
                    "action",
                    format!(
                        "waypoint {j} outside the map ({} waypoints)",
                        self.map.len()
                    ),
                ))
            }
            _ => Ok(()),
        }
    }
}

fn count(name: &'static str) -> Output {
    Output::Note(Note::count(name))
}

#[cfg(test)]
mod tests {
    use super::*;
    use sarp_agent::ModelConfig;
    use sarp_wire::TaskOutcome;
    use sarp_world::{DataDir, WaypointMap, World};
    use std::sync::{Arc, OnceLock};

    const FLOOR_PLAN: &str = "FloorPlan1";
    const TASKS: &str = "sarp/test/tasks";
    const COMMANDS: &str = "sarp/test/robot/r1/command";

    /// A world, the scene of the placement a task stands the robot in, and that task.
    struct Fixture {
        sim: SimWorld,
        scene: Scene,
        spec: TaskSpec,
    }

    /// `SARP_DATA_DIR`, else `../shared/data` beside the repository.
    fn data_dir() -> DataDir {
        DataDir::resolve(Some(sarp_testkit::data_dir())).expect("the data directory")
    }

    fn fixture() -> &'static Fixture {
        static F: OnceLock<Fixture> = OnceLock::new();
        F.get_or_init(|| {
            let world = World::load(&data_dir()).expect("the world loads");
            let planned = sarp_sim::plan_task(&world, FLOOR_PLAN, None, 1, 3).expect("a task");
            let trial = world
                .trials(FLOOR_PLAN)
                .nth(planned.placement)
                .expect("the task's placement");
            let scene = world.scene_of(trial).expect("its scene");
            Fixture {
                sim: SimWorld {
                    world: Arc::new(world),
                    detector: sarp_sim::default_training().model,
                    model: ModelConfig::default(),
                },
                scene,
                spec: planned.spec,
            }
        })
    }

    fn map() -> &'static WaypointMap {
        fixture()
            .sim
            .world
            .waypoints(FLOOR_PLAN)
            .expect("the waypoints")
    }

    /// Robot r1 standing in the task's placement, whose moves take `move_ms`.
    fn robot(move_ms: u64) -> RobotCore<'static, WaypointMap> {
        let f = fixture();
        let settings = SimRobotSettings {
            robot_id: "r1".into(),
            floor_plan: FLOOR_PLAN.into(),
            placement: 0,
            placements: Vec::new(),
            move_ms,
        };
        RobotCore::new(&f.sim, &settings, vec![&f.scene], map())
    }

    fn spec() -> TaskSpec {
        fixture().spec.clone()
    }

    fn start() -> u32 {
        spec().start_waypoints[0]
    }

    /// A waypoint next to the start.
    fn neighbour() -> u32 {
        map().neighbours(start() as usize)[0] as u32
    }

    fn ms(n: u64) -> Now {
        Duration::from_millis(n)
    }

    fn command(step: u32, action: Action) -> Command {
        Command {
            task_id: spec().task_id,
            robot_id: "r1".into(),
            step,
            action,
            belief: Vec::new(),
            biased: false,
        }
    }

    fn ended(task_id: &str) -> TaskEvent {
        TaskEvent::Ended(TaskOutcome {
            task_id: task_id.into(),
            reported_location: None,
            total_cost: 0.0,
            steps: 1,
            reason: "reported".into(),
        })
    }

    /// The robot in the task, after its step 0.
    fn in_task(move_ms: u64) -> RobotCore<'static, WaypointMap> {
        let mut r = robot(move_ms);
        r.on_task_event(ms(0), TASKS, &TaskEvent::Assigned(spec()));
        r
    }

    /// The observations among `out`.
    fn observations(out: &[Output]) -> Vec<&Observation> {
        out.iter()
            .filter_map(|o| match o {
                Output::Observation(obs) => Some(obs),
                _ => None,
            })
            .collect()
    }

    /// A perception then the observation of `step`: what executing a step says.
    fn assert_step(out: &[Output], step: u32, action: Option<Action>) -> Observation {
        let [Output::Perception(p), Output::Observation(obs)] = out else {
            panic!("a perception then an observation: {out:?}");
        };
        assert_eq!((obs.step, obs.action), (step, action));
        assert_eq!(
            (obs.task_id.as_str(), obs.robot_id.as_str()),
            (spec().task_id.as_str(), "r1")
        );
        assert_eq!(obs.local_graph_seq, Some(p.seq));
        assert_eq!(p.robot_id, "r1");
        obs.clone()
    }

    #[test]
    fn an_assignment_says_what_the_robot_sees_at_its_start() {
        let mut r = robot(0);
        let out = r.on_task_event(ms(0), TASKS, &TaskEvent::Assigned(spec()));
        let obs = assert_step(&out, 0, None);
        assert_eq!((obs.waypoint, obs.cost), (start(), 0.0));
        assert_eq!(r.task_id(), Some(spec().task_id.as_str()));
        assert_eq!(r.next_deadline(), None);
    }

    #[test]
    fn an_assignment_sent_again_is_answered_again_only_before_any_command() {
        let mut r = robot(0);
        let first = r.on_task_event(ms(0), TASKS, &TaskEvent::Assigned(spec()));
        let again = r.on_task_event(ms(1), TASKS, &TaskEvent::Assigned(spec()));
        assert_eq!(
            again,
            vec![
                Output::Observation(observations(&first)[0].clone()),
                Output::Note(Note::count("observations_resent")),
            ]
        );
        r.on_command(ms(2), COMMANDS, &command(1, Action::Go(neighbour())));
        let after = r.on_task_event(ms(3), TASKS, &TaskEvent::Assigned(spec()));
        assert_eq!(after, vec![]);
    }

    #[test]
    fn a_command_is_executed_and_sent_again_it_is_answered_without_moving() {
        let mut r = in_task(0);
        let cmd = command(1, Action::Go(neighbour()));
        assert_eq!(r.check_command(&cmd), Ok(()));
        let out = r.on_command(ms(1), COMMANDS, &cmd);
        let obs = assert_step(&out, 1, Some(cmd.action));
        assert!(obs.cost > 0.0, "{obs:?}");
        assert_eq!(r.check_command(&cmd), Ok(()));
        let again = r.on_command(ms(2), COMMANDS, &cmd);
        assert_eq!(
            again,
            vec![
                Output::Observation(obs),
                Output::Note(Note::count("observations_resent")),
            ]
        );
    }

    #[test]
    fn a_report_moves_nothing_and_says_nothing() {
        let mut r = in_task(0);
        let cmd = command(1, Action::Report(start()));
        assert_eq!(r.check_command(&cmd), Ok(()));
        assert_eq!(r.on_command(ms(1), COMMANDS, &cmd), vec![]);
    }

    #[test]
    fn a_command_of_an_ended_task_is_counted_not_rejected() {
        let mut r = in_task(0);
        assert_eq!(
            r.on_task_event(ms(1), TASKS, &ended(&spec().task_id)),
            vec![]
        );
        assert_eq!(r.task_id(), None);
        let cmd = command(1, Action::Go(neighbour()));
        assert_eq!(r.check_command(&cmd), Ok(()));
        assert_eq!(
            r.on_command(ms(2), COMMANDS, &cmd),
            vec![Output::Note(Note::count("commands_of_ended_tasks"))]
        );
        // Its assignment, sent again by one who missed the end, does not start it again.
        assert_eq!(
            r.on_task_event(ms(3), TASKS, &TaskEvent::Assigned(spec())),
            vec![Output::Note(Note::count("assignments_of_ended_tasks"))]
        );
        assert_eq!(r.task_id(), None);
    }

    #[test]
    fn a_command_of_a_step_moved_past_of_another_task_or_off_the_map_is_rejected() {
        let mut r = in_task(0);
        r.on_command(ms(1), COMMANDS, &command(2, Action::Go(neighbour())));
        let stale = command(1, Action::Go(start()));
        let why = Rejection::StaleStep { step: 1, last: 2 };
        assert_eq!(r.check_command(&stale), Err(why.clone()));
        // The core refuses it itself too, for an adapter that does not check.
        assert_eq!(
            r.on_command(ms(2), COMMANDS, &stale),
            vec![Output::Note(Note::reject(COMMANDS, why))]
        );
        let other = Command {
            task_id: "another".into(),
            ..command(3, Action::Go(start()))
        };
        assert_eq!(
            r.check_command(&other),
            Err(Rejection::UnknownTask("another".into()))
        );
        let off = command(3, Action::Go(map().len() as u32));
        assert!(
            matches!(r.check_command(&off), Err(Rejection::Invalid(_))),
            "{:?}",
            r.check_command(&off)
        );
    }

    #[test]
    fn a_task_in_another_floor_plan_is_ignored() {
        let mut r = robot(0);
        let spec = TaskSpec {
            scene: "FloorPlan2".into(),
            ..spec()
        };
        let out = r.on_task_event(ms(0), TASKS, &TaskEvent::Assigned(spec));
        assert!(
            matches!(
                &out[..],
                [Output::Note(Note::Log {
                    level: sarp_bus::core::Level::Warn,
                    ..
                })]
            ),
            "{out:?}"
        );
        assert_eq!(r.task_id(), None);
    }

    #[test]
    fn a_task_not_naming_the_robot_is_not_its_own() {
        let mut r = robot(0);
        let spec = TaskSpec {
            robots: vec!["r2".into()],
            ..spec()
        };
        assert_eq!(
            r.on_task_event(ms(0), TASKS, &TaskEvent::Assigned(spec)),
            vec![]
        );
        assert_eq!(r.task_id(), None);
    }

    #[test]
    fn a_move_is_answered_at_its_deadline() {
        let mut r = in_task(500);
        let cmd = command(1, Action::Go(neighbour()));
        assert_eq!(r.on_command(ms(100), COMMANDS, &cmd), vec![]);
        assert_eq!(r.next_deadline(), Some(ms(600)));
        assert_eq!(r.on_timer(ms(599)), vec![]);
        assert_step(&r.on_timer(ms(600)), 1, Some(cmd.action));
        assert_eq!(r.next_deadline(), None);
        assert_eq!(r.on_timer(ms(700)), vec![]);
    }

    #[test]
    fn events_during_a_move_wait_for_it_in_the_order_they_came() {
        let mut r = in_task(500);
        let cmd = command(1, Action::Go(neighbour()));
        r.on_command(ms(0), COMMANDS, &cmd);
        // The command sent again and the task's end, while it drives: both wait.
        assert_eq!(r.check_command(&cmd), Ok(()));
        assert_eq!(r.on_command(ms(100), COMMANDS, &cmd), vec![]);
        assert_eq!(
            r.on_task_event(ms(200), TASKS, &ended(&cmd.task_id)),
            vec![]
        );
        assert_eq!(r.task_id(), Some(cmd.task_id.as_str()));
        // At the deadline: the move's answer, then the command again (its answer again), then
        // the end.
        let out = r.on_timer(ms(500));
        let obs = assert_step(&out[..2], 1, Some(cmd.action));
        assert_eq!(
            out[2..],
            [
                Output::Observation(obs),
                Output::Note(Note::count("observations_resent")),
            ]
        );
        assert_eq!(r.task_id(), None);
        assert_eq!(r.next_deadline(), None);
    }

    #[test]
    fn an_event_after_a_deadline_not_yet_served_comes_after_the_move() {
        let mut r = in_task(500);
        let go = command(1, Action::Go(neighbour()));
        r.on_command(ms(0), COMMANDS, &go);
        let back = command(2, Action::Go(start()));
        // Two moves: the second starts when the first is done and waits its own time.
        let out = r.on_command(ms(650), COMMANDS, &back);
        assert_step(&out, 1, Some(go.action));
        assert_eq!(r.next_deadline(), Some(ms(1150)));
        let out = r.on_task_event(ms(700), TASKS, &ended(&go.task_id));
        assert_eq!(out, vec![]);
        let out = r.on_timer(ms(1150));
        assert_step(&out, 2, Some(back.action));
        assert_eq!(r.task_id(), None);
    }

    #[test]
    fn during_a_move_a_command_is_checked_when_its_turn_comes() {
        let mut r = in_task(500);
        r.on_command(ms(0), COMMANDS, &command(2, Action::Go(neighbour())));
        let stale = command(1, Action::Go(start()));
        assert_eq!(r.check_command(&stale), Ok(()));
        let off = command(3, Action::Go(map().len() as u32));
        assert!(matches!(r.check_command(&off), Err(Rejection::Invalid(_))));
        r.on_command(ms(100), COMMANDS, &stale);
        let out = r.on_timer(ms(500));
        assert_eq!(
            out[2..],
            [Output::Note(Note::reject(
                COMMANDS,
                Rejection::StaleStep { step: 1, last: 2 }
            ))]
        );
    }

    #[test]
    fn ended_tasks_are_remembered_up_to_a_bound() {
        let mut r = robot(0);
        for i in 0..=ENDED_TASKS_KEPT {
            r.on_task_event(ms(0), TASKS, &ended(&format!("t{i}")));
        }
        let oldest = TaskSpec {
            task_id: "t0".into(),
            ..spec()
        };
        let newest = TaskSpec {
            task_id: format!("t{ENDED_TASKS_KEPT}"),
            ..spec()
        };
        let out = r.on_task_event(ms(1), TASKS, &TaskEvent::Assigned(newest));
        assert_eq!(
            out,
            vec![Output::Note(Note::count("assignments_of_ended_tasks"))]
        );
        let out = r.on_task_event(ms(2), TASKS, &TaskEvent::Assigned(oldest));
        assert_eq!(out.len(), 2, "the oldest end is forgotten: {out:?}");
    }
}
