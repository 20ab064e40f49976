//! One ROS 2 robot's stand-in on the sarp side, without I/O: [`BridgeCore`] takes the time and
//! one event (a task event, a command, the robot's pose, its detector's boxes, the timer) and
//! returns what to do ([`Output`]): a goal for Nav2, the robot's perception and observation as
//! a sarp robot publishes them, its sarp liveliness, counts and log lines.
//!
//! A step: a `Go` (or, for step 0, the task's start waypoint) becomes a goal at the waypoint;
//! the robot has arrived once a pose (its `amcl_pose`, or its `map -> odom -> base_link`
//! transforms) is within `arrive_m` of it; then the boxes of the next
//! `dwell_s` are its look (the last array that came): placed in the map by their header's frame,
//! labelled through the class table, related by `sarp_world::support::relations` (the rule of
//! the simulated scenes), and the observation is `Detected` when a box of the target's type
//! with at least `detect_score` lies in the waypoint's region. A robot that has not arrived
//! `goal_timeout_s` after its goal is stuck: its sarp token goes (the policy goes on without
//! it). A robot without a pose for `robot_lost_s` is gone until a pose comes again.

use crate::settings::BridgeSettings;
use nalgebra::{Isometry3, Point3, Quaternion as NQuaternion, Translation3, UnitQuaternion};
use sarp_bus::core::{Note, Now};
use sarp_ros2::msg::builtin_interfaces::Time;
use sarp_ros2::msg::geometry_msgs::{
    Point, Pose, PoseStamped, PoseWithCovarianceStamped, Transform,
};
use sarp_ros2::msg::std_msgs::Header;
use sarp_ros2::msg::tf2_msgs::TFMessage;
use sarp_ros2::msg::vision_msgs::Detection3DArray;
use sarp_ros2::{check, frame};
use sarp_sim::Motion;
use sarp_wire::perception::{LabelSet, RawPerception};
use sarp_wire::{
    Action, Command, Detection, LocalSceneGraph, Observation, Rejection, Relation,
    TargetObservation, TaskEvent, TaskSpec,
};
use sarp_world::SearchMap;
use std::collections::{BTreeSet, VecDeque};
use std::time::Duration;

/// How many ended task ids a robot remembers (an assignment of one is ignored).
const ENDED_TASKS_KEPT: usize = 64;

/// What the adapter does for the core.
#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    /// Publish on the robot's `goal_pose`.
    Goal(PoseStamped),
    /// Publish on the robot's raw perception key.
    Perception(RawPerception),
    /// Publish on the robot's observation key.
    Observation(Observation),
    /// The robot's sarp liveliness token: declared (true) or undeclared.
    Alive(bool),
    /// Count or log.
    Note(Note),
}

/// What the core needs of the world besides the map.
#[derive(Clone, Copy)]
pub struct Vocabulary<'a> {
    /// Every AI2-THOR type a box may be labelled with.
    pub labels: &'a LabelSet,
    /// The types that are receptacles (what things are `on` or `in`).
    pub receptacles: &'a BTreeSet<String>,
}

/// A box placed in sarp's world frame.
#[derive(Debug, Clone, PartialEq)]
struct Seen {
    label: String,
    score: f64,
    at: Point3<f64>,
}

#[derive(Debug, Clone, PartialEq)]
enum Phase {
    Driving { since: Now },
    Dwelling { until: Now, seen: Option<Vec<Seen>> },
}

/// The step being carried out.
#[derive(Debug, Clone, PartialEq)]
struct Mission {
    to: usize,
    step: u32,
    action: Option<Action>,
    cost: f64,
    phase: Phase,
}

/// One ROS 2 robot's protocol state on `map`.
pub struct BridgeCore<'a, M: SearchMap> {
    id: String,
    namespace: String,
    scene: String,
    settings: BridgeSettings,
    map: &'a M,
    words: Vocabulary<'a>,
    motion: Motion,
    current: Option<TaskSpec>,
    at: usize,
    last_step: u32,
    last_observation: Option<Observation>,
    ended: VecDeque<String>,
    mission: Option<Mission>,
    /// The last pose (sarp's frame) and when it came.
    pose: Option<(Now, Isometry3<f64>)>,
    /// The latest `map -> odom` and `odom -> base_link` transforms (ROS's map frame).
    map_odom: Option<Isometry3<f64>>,
    odom_base: Option<Isometry3<f64>>,
    alive: bool,
    stuck: bool,
    images: u64,
}

fn secs(s: f64) -> Duration {
    Duration::from_secs_f64(s)
}

fn count(name: &'static str) -> Output {
    Output::Note(Note::count(name))
}

impl<'a, M: SearchMap> BridgeCore<'a, M> {
    /// A robot `id` in ROS namespace `namespace`, serving tasks in `scene` on `map`.
    pub fn new(
        id: &str,
        namespace: &str,
        scene: &str,
        settings: BridgeSettings,
        map: &'a M,
        words: Vocabulary<'a>,
        motion: Motion,
    ) -> Self {
        Self {
            id: id.into(),
            namespace: namespace.trim_matches('/').into(),
            scene: scene.into(),
            settings,
            map,
            words,
            motion,
            current: None,
            at: 0,
            last_step: 0,
            last_observation: None,
            ended: VecDeque::new(),
            mission: None,
            pose: None,
            alive: false,
            stuck: false,
            images: 0,
            map_odom: None,
            odom_base: None,
        }
    }

    /// The task the robot is in, if any.
    pub fn task_id(&self) -> Option<&str> {
        self.current.as_ref().map(|s| s.task_id.as_str())
    }

    /// When the adapter must call [`BridgeCore::on_timer`].
    pub fn next_deadline(&self) -> Option<Now> {
        let lost = self
            .pose
            .filter(|_| self.alive)
            .map(|(t, _)| t + secs(self.settings.robot_lost_s));
        let step = self.mission.as_ref().map(|m| match &m.phase {
            Phase::Driving { since } => *since + secs(self.settings.goal_timeout_s),
            Phase::Dwelling { until, .. } => *until,
        });
        [lost, step].into_iter().flatten().min()
    }

    /// A task event (after the bus's checks).
    pub fn on_task_event(&mut self, now: Now, key: &str, event: &TaskEvent) -> Vec<Output> {
        match event {
            TaskEvent::Assigned(spec) => self.assigned(now, key, spec),
            TaskEvent::Ended(o) => {
                self.ended_task(&o.task_id);
                Vec::new()
            }
            TaskEvent::RobotLost { .. } => Vec::new(),
        }
    }

    fn assigned(&mut self, now: Now, key: &str, spec: &TaskSpec) -> Vec<Output> {
        let Some(index) = spec.robots.iter().position(|r| *r == self.id) else {
            return Vec::new();
        };
        if self.ended.contains(&spec.task_id) {
            return vec![count("assignments_of_ended_tasks")];
        }
        if self.task_id() == Some(spec.task_id.as_str()) {
            return match &self.last_observation {
                Some(o) if self.last_step == 0 => {
                    vec![Output::Observation(o.clone()), count("observations_resent")]
                }
                _ => Vec::new(),
            };
        }
        if spec.scene != self.scene {
            return vec![Output::Note(Note::warn(format!(
                "task {:?} is in {:?}, this bridge serves {:?}; ignored",
                spec.task_id, spec.scene, self.scene
            )))];
        }
        let start = spec.start_waypoints.get(index).copied().unwrap_or(0) as usize;
        if start >= self.map.len() {
            let why = Rejection::invalid(
                "start_waypoints",
                format!("waypoint {start} outside the map ({})", self.map.len()),
            );
            return vec![Output::Note(Note::reject(key, why))];
        }
        self.current = Some(spec.clone());
        self.last_step = 0;
        self.last_observation = None;
        self.at = start;
        // Step 0: the robot goes to its start waypoint and looks there (nothing charged).
        self.start(now, start, 0, None, 0.0)
    }

    fn ended_task(&mut self, task_id: &str) {
        if !self.ended.iter().any(|t| t == task_id) {
            self.ended.push_back(task_id.to_owned());
            if self.ended.len() > ENDED_TASKS_KEPT {
                self.ended.pop_front();
            }
        }
        if self.task_id() == Some(task_id) {
            self.current = None;
            self.mission = None;
            self.last_observation = None;
            // Stuck in that task; the next may find it free (its next pose makes it alive).
            self.stuck = false;
        }
    }

    /// The check of a command for `Counters::admit_with`: of another task, of a step moved
    /// past, to a waypoint outside the map.
    pub fn check_command(&self, cmd: &Command) -> Result<(), Rejection> {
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
        match cmd.action {
            Action::Go(j) | Action::Report(j) if j as usize >= self.map.len() => Err(
                Rejection::invalid("action", format!("waypoint {j} outside the map")),
            ),
            _ => Ok(()),
        }
    }

    /// A command (after [`BridgeCore::check_command`]).
    pub fn on_command(&mut self, now: Now, key: &str, cmd: &Command) -> Vec<Output> {
        if self.task_id() != Some(cmd.task_id.as_str()) {
            return vec![count("commands_of_ended_tasks")];
        }
        if self.stuck {
            return vec![count("commands_to_a_stuck_robot")];
        }
        if cmd.step == self.last_step {
            return match self
                .last_observation
                .as_ref()
                .filter(|o| o.step == cmd.step)
            {
                Some(o) => vec![Output::Observation(o.clone()), count("observations_resent")],
                None if self.mission.is_some() => Vec::new(),
                None => {
                    let why = Rejection::StaleStep {
                        step: cmd.step,
                        last: self.last_step,
                    };
                    vec![Output::Note(Note::reject(key, why))]
                }
            };
        }
        self.last_step = cmd.step;
        let Action::Go(to) = cmd.action else {
            return Vec::new();
        };
        let to = to as usize;
        let cost = self.motion.cost(self.map, self.at, to);
        self.start(now, to, cmd.step, Some(cmd.action), cost)
    }

    /// Sends the robot to `to` for `step`.
    fn start(
        &mut self,
        now: Now,
        to: usize,
        step: u32,
        action: Option<Action>,
        cost: f64,
    ) -> Vec<Output> {
        self.mission = Some(Mission {
            to,
            step,
            action,
            cost,
            phase: Phase::Driving { since: now },
        });
        let mut out = vec![Output::Goal(self.goal(now, to))];
        // A robot standing at its goal has arrived.
        if let Some((_, p)) = self.pose {
            out.extend(self.arrive_if_there(now, &p));
        }
        out
    }

    /// The goal pose of waypoint `to` in the robot's map frame.
    fn goal(&self, now: Now, to: usize) -> PoseStamped {
        let p = self.map.position(to);
        let [x, y, _] = frame::point_to_ros([p.x, p.y, p.z]);
        let [mx, my, myaw] = self.settings.site_in_map;
        let (s, c) = myaw.sin_cos();
        let q = frame::yaw_to_ros_quaternion(myaw);
        PoseStamped {
            header: Header {
                stamp: Time::from_nanos(now.as_nanos() as i64),
                frame_id: self.settings.map_frame.clone(),
            },
            pose: Pose {
                position: Point {
                    x: mx + c * x - s * y,
                    y: my + s * x + c * y,
                    z: 0.0,
                },
                orientation: sarp_ros2::msg::geometry_msgs::Quaternion {
                    x: q[0],
                    y: q[1],
                    z: q[2],
                    w: q[3],
                },
            },
        }
    }

    /// A point of the robot's map frame in sarp's world frame.
    fn to_world(&self, p: &Point) -> Point3<f64> {
        let [mx, my, myaw] = self.settings.site_in_map;
        let (s, c) = (-myaw).sin_cos();
        let (dx, dy) = (p.x - mx, p.y - my);
        let site = [c * dx - s * dy, s * dx + c * dy, p.z];
        Point3::from(frame::point_from_ros(site))
    }

    /// A pose of the robot's map frame in sarp's world frame.
    fn pose_to_world(&self, p: &Pose) -> Isometry3<f64> {
        let t = self.to_world(&p.position);
        let o = &p.orientation;
        let yaw = -self.settings.site_in_map[2];
        let turn = frame::yaw_to_ros_quaternion(yaw);
        // The site's rotation = the turn out of the map frame, then the pose's own.
        let q = mul(turn, [o.x, o.y, o.z, o.w]);
        let [x, y, z, w] = frame::quaternion_from_ros(q);
        Isometry3::from_parts(
            Translation3::from(t.coords),
            UnitQuaternion::from_quaternion(NQuaternion::new(w, x, y, z)),
        )
    }

    /// The robot's pose (`amcl_pose`), after the adapter's checks of the attachment.
    pub fn on_pose(&mut self, now: Now, msg: &PoseWithCovarianceStamped) -> Vec<Output> {
        let mut out = self.on_timer(now);
        if msg.header.frame_id != self.settings.map_frame {
            out.push(Output::Note(Note::warn(format!(
                "robot {}: pose in frame {:?}, expected {:?}",
                self.id, msg.header.frame_id, self.settings.map_frame
            ))));
            out.push(count("rejected.ros2_unknown_frame"));
            return out;
        }
        out.extend(self.take_pose(now, &msg.pose.pose));
        out
    }

    /// Transforms (`/tf`): the robot's `map -> odom` and `odom -> base_link` (or `map ->
    /// base_link`) make its pose; other frames (other robots', sensors') are not its pose.
    pub fn on_transforms(&mut self, now: Now, msg: &TFMessage) -> Vec<Output> {
        let mut out = self.on_timer(now);
        let mut moved = None;
        for t in &msg.transforms {
            let (parent, child) = (
                self.frame(&t.header.frame_id),
                self.frame(&t.child_frame_id),
            );
            let (map, odom, base) = (
                self.settings.map_frame.as_str(),
                self.settings.odom_frame.as_str(),
                self.settings.base_frame.as_str(),
            );
            let slot = match (parent, child) {
                (p, c) if p == map && c == base => None,
                (p, c) if p == map && c == odom => Some(true),
                (p, c) if p == odom && c == base => Some(false),
                _ => continue,
            };
            let pose = pose_of(&t.transform);
            if let Err(e) = check::pose(&pose) {
                out.push(Output::Note(Note::warn(format!(
                    "robot {}: transform {parent} -> {child} refused: {e}",
                    self.id
                ))));
                out.push(count("rejected.ros2_bad_pose"));
                continue;
            }
            let iso = isometry(&pose);
            moved = match slot {
                None => Some(iso),
                Some(true) => {
                    self.map_odom = Some(iso);
                    self.odom_base.map(|b| iso * b)
                }
                Some(false) => {
                    self.odom_base = Some(iso);
                    self.map_odom.map(|m| m * iso)
                }
            }
            .or(moved);
        }
        if let Some(m) = moved {
            out.extend(self.take_pose(now, &pose_msg(&m)));
        }
        out
    }

    /// A frame's name as the settings name it: no leading `/`, the robot's namespace prefix
    /// (`robot1/odom`) taken off.
    fn frame<'f>(&self, name: &'f str) -> &'f str {
        let name = name.trim_start_matches('/');
        let ns = self.namespace.trim_matches('/');
        match name.strip_prefix(ns).and_then(|r| r.strip_prefix('/')) {
            Some(rest) if !ns.is_empty() => rest,
            _ => name,
        }
    }

    /// The robot's pose in its map frame, checked: it is alive, and it may have arrived.
    fn take_pose(&mut self, now: Now, p: &Pose) -> Vec<Output> {
        let mut out = Vec::new();
        if let Err(e) = check::pose(p) {
            out.push(Output::Note(Note::warn(format!(
                "robot {}: pose refused: {e}",
                self.id
            ))));
            out.push(count("rejected.ros2_bad_pose"));
            return out;
        }
        let pose = self.pose_to_world(p);
        self.pose = Some((now, pose));
        if !self.alive && !self.stuck {
            self.alive = true;
            out.push(Output::Alive(true));
        }
        out.extend(self.arrive_if_there(now, &pose));
        out
    }

    fn arrive_if_there(&mut self, now: Now, pose: &Isometry3<f64>) -> Vec<Output> {
        let Some(m) = self.mission.as_mut() else {
            return Vec::new();
        };
        if !matches!(m.phase, Phase::Driving { .. }) {
            return Vec::new();
        }
        let goal = self.map.position(m.to);
        let here = Point3::from(pose.translation.vector);
        let d = (goal.x - here.x).hypot(goal.z - here.z);
        if d <= self.settings.arrive_m {
            m.phase = Phase::Dwelling {
                until: now + secs(self.settings.dwell_s),
                seen: None,
            };
            self.at = m.to;
        }
        Vec::new()
    }

    /// The robot's detector output (`detections`), after the adapter's checks.
    pub fn on_detections(&mut self, now: Now, msg: &Detection3DArray) -> Vec<Output> {
        let mut out = self.on_timer(now);
        let dwelling = matches!(
            self.mission.as_ref().map(|m| &m.phase),
            Some(Phase::Dwelling { .. })
        );
        if !dwelling {
            out.push(count("detections_while_not_looking"));
            return out;
        }
        let mut seen = Vec::with_capacity(msg.detections.len());
        for d in &msg.detections {
            let Some(best) = d
                .results
                .iter()
                .filter(|h| h.hypothesis.score.is_finite())
                .max_by(|a, b| a.hypothesis.score.total_cmp(&b.hypothesis.score))
            else {
                out.push(count("rejected.ros2_no_hypothesis"));
                continue;
            };
            let class = &best.hypothesis.class_id;
            let label = self.settings.classes.get(class).unwrap_or(class);
            if !self.words.labels.contains(label) {
                out.push(count("rejected.ros2_unknown_class"));
                continue;
            }
            if let Err(e) = check::pose(&d.bbox.center) {
                out.push(Output::Note(Note::warn(format!(
                    "robot {}: box {:?} refused: {e}",
                    self.id, d.id
                ))));
                out.push(count("rejected.ros2_bad_pose"));
                continue;
            }
            let frame_id = if d.header.frame_id.is_empty() {
                &msg.header.frame_id
            } else {
                &d.header.frame_id
            };
            let Some(at) = self.place(frame_id, &d.bbox.center.position) else {
                out.push(Output::Note(Note::warn(format!(
                    "robot {}: box in unknown frame {frame_id:?}",
                    self.id
                ))));
                out.push(count("rejected.ros2_unknown_frame"));
                continue;
            };
            seen.push(Seen {
                label: label.clone(),
                score: best.hypothesis.score.clamp(0.0, 1.0),
                at,
            });
        }
        if let Some(Mission {
            phase: Phase::Dwelling { seen: s, .. },
            ..
        }) = self.mission.as_mut()
        {
            *s = Some(seen);
        }
        out
    }

    /// A box centre in `frame_id`, in sarp's world frame: the map frame as it is, the robot's
    /// body frame through its pose.
    fn place(&self, frame_id: &str, p: &Point) -> Option<Point3<f64>> {
        if frame_id == self.settings.map_frame {
            return Some(self.to_world(p));
        }
        let body = format!("{}/{}", self.namespace, self.settings.base_frame);
        if frame_id == self.settings.base_frame || frame_id == body {
            let (_, pose) = self.pose?;
            let local = Point3::from(frame::point_from_ros([p.x, p.y, p.z]));
            return Some(pose * local);
        }
        None
    }

    /// The time is `now`: a look that is over becomes the step's perception and observation;
    /// a goal not reached in time makes the robot stuck; a silent robot is gone.
    pub fn on_timer(&mut self, now: Now) -> Vec<Output> {
        let mut out = Vec::new();
        if let Some((t, _)) = self.pose {
            if self.alive && now >= t + secs(self.settings.robot_lost_s) {
                self.alive = false;
                out.push(Output::Alive(false));
                out.push(Output::Note(Note::warn(format!(
                    "robot {}: no pose for {} s: gone",
                    self.id, self.settings.robot_lost_s
                ))));
            }
        }
        let Some(m) = self.mission.clone() else {
            return out;
        };
        match &m.phase {
            Phase::Driving { since } if now >= *since + secs(self.settings.goal_timeout_s) => {
                self.mission = None;
                self.stuck = true;
                if self.alive {
                    self.alive = false;
                    out.push(Output::Alive(false));
                }
                out.push(Output::Note(Note::warn(format!(
                    "robot {}: did not reach waypoint {} within {} s: stuck",
                    self.id, m.to, self.settings.goal_timeout_s
                ))));
            }
            Phase::Dwelling { until, seen } if now >= *until => {
                self.mission = None;
                out.extend(self.look(now, &m, seen.clone().unwrap_or_default()));
            }
            _ => {}
        }
        out
    }

    /// The step's image and observation from what the robot saw.
    fn look(&mut self, now: Now, m: &Mission, seen: Vec<Seen>) -> Vec<Output> {
        let Some(spec) = self.current.clone() else {
            return Vec::new();
        };
        let pose = match self.pose {
            Some((_, p)) => p,
            None => return Vec::new(),
        };
        let inverse = pose.inverse();
        let things: Vec<(&str, Point3<f64>, bool)> = seen
            .iter()
            .map(|s| {
                let receptacle = self.words.receptacles.contains(&s.label);
                (s.label.as_str(), s.at, receptacle)
            })
            .collect();
        let relations = sarp_world::support::relations(&things)
            .into_iter()
            .map(|(s, p, o)| Relation {
                subject: s as u32,
                predicate: p.as_str().into(),
                object: o as u32,
                score: 1.0,
            })
            .collect();
        let g = LocalSceneGraph {
            robot_id: self.id.clone(),
            seq: self.images,
            stamp_ns: now.as_nanos() as u64,
            pose,
            detections: seen
                .iter()
                .map(|s| Detection {
                    label: s.label.clone(),
                    score: s.score as f32,
                    bbox_xyxy: [0.0; 4],
                    centroid_camera: inverse * s.at,
                })
                .collect(),
            relations,
        };
        self.images += 1;
        let confident = LocalSceneGraph {
            detections: g
                .detections
                .iter()
                .filter(|d| f64::from(d.score) >= self.settings.detect_score)
                .cloned()
                .collect(),
            relations: Vec::new(),
            ..g.clone()
        };
        let detected = self.map.detected_at(&confident, &spec.target, m.to);
        let obs = Observation {
            task_id: spec.task_id.clone(),
            robot_id: self.id.clone(),
            step: m.step,
            action: m.action,
            observation: if detected {
                TargetObservation::Detected
            } else {
                TargetObservation::NotDetected
            },
            waypoint: m.to as u32,
            pose,
            cost: m.cost,
            local_graph_seq: Some(g.seq),
        };
        self.last_observation = Some(obs.clone());
        vec![
            Output::Perception(RawPerception::from_local(&g)),
            Output::Observation(obs),
        ]
    }
}

/// The Hamilton product `a * b` of quaternions given as (x, y, z, w).
/// A transform as the pose of its child in its parent.
fn pose_of(t: &Transform) -> Pose {
    let (v, q) = (&t.translation, &t.rotation);
    Pose {
        position: Point {
            x: v.x,
            y: v.y,
            z: v.z,
        },
        orientation: *q,
    }
}

/// A checked pose as an isometry (ROS's frame).
fn isometry(p: &Pose) -> Isometry3<f64> {
    let o = &p.orientation;
    Isometry3::from_parts(
        Translation3::new(p.position.x, p.position.y, p.position.z),
        UnitQuaternion::from_quaternion(NQuaternion::new(o.w, o.x, o.y, o.z)),
    )
}

/// An isometry (ROS's frame) as a pose message.
fn pose_msg(m: &Isometry3<f64>) -> Pose {
    let (t, q) = (m.translation.vector, m.rotation.coords);
    Pose {
        position: Point {
            x: t.x,
            y: t.y,
            z: t.z,
        },
        orientation: sarp_ros2::msg::geometry_msgs::Quaternion {
            x: q.x,
            y: q.y,
            z: q.z,
            w: q.w,
        },
    }
}

fn mul(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    let (ax, ay, az, aw) = (a[0], a[1], a[2], a[3]);
    let (bx, by, bz, bw) = (b[0], b[1], b[2], b[3]);
    [
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3 as Vector3N;
    use sarp_ros2::msg::geometry_msgs::{
        PoseWithCovariance, Quaternion, TransformStamped, Vector3,
    };
    use sarp_ros2::msg::vision_msgs::Detection3D;
    use sarp_wire::TaskOutcome;
    use sarp_world::WaypointMap;
    use std::f64::consts::FRAC_PI_2;

    const KEY: &str = "sarp/test/tasks";

    /// Three waypoints on a line along sarp's x (ROS x), 2 m apart.
    fn map() -> WaypointMap {
        WaypointMap::from_graph(
            (0..3)
                .map(|i| Point3::new(2.0 * i as f64, 0.0, 0.0))
                .collect(),
            &[(0, 1, 2.0), (1, 2, 2.0)],
            &[],
        )
    }

    fn words() -> (LabelSet, BTreeSet<String>) {
        (
            LabelSet::new(["Mug", "CounterTop"]),
            BTreeSet::from(["CounterTop".to_string()]),
        )
    }

    fn motion() -> Motion {
        Motion {
            p_move: 1.0,
            stay_cost: 1.0,
            move_cost: 1.0,
            unit_distance: 1.0,
        }
    }

    fn spec() -> TaskSpec {
        TaskSpec {
            task_id: "t1".into(),
            scene: "FloorPlan1".into(),
            target: "Mug".into(),
            robots: vec!["r1".into()],
            start_waypoints: vec![0],
            seed: 1,
        }
    }

    fn at_s(s: f64) -> Now {
        Duration::from_secs_f64(s)
    }

    fn pose_at(x: f64, y: f64) -> PoseWithCovarianceStamped {
        PoseWithCovarianceStamped {
            header: Header {
                stamp: Time::default(),
                frame_id: "map".into(),
            },
            pose: PoseWithCovariance {
                pose: Pose {
                    position: Point { x, y, z: 0.0 },
                    orientation: Quaternion::default(),
                },
                covariance: [0.0; 36],
            },
        }
    }

    fn boxes(items: &[(&str, f64, [f64; 3], &str)]) -> Detection3DArray {
        Detection3DArray {
            header: Header {
                stamp: Time::default(),
                frame_id: "map".into(),
            },
            detections: items
                .iter()
                .map(|(class, score, [x, y, z], frame)| {
                    let header = Header {
                        stamp: Time::default(),
                        frame_id: (*frame).into(),
                    };
                    let at = Point {
                        x: *x,
                        y: *y,
                        z: *z,
                    };
                    Detection3D::single(header, class, *score, at, 0.2, String::new())
                })
                .collect(),
        }
    }

    fn counts(out: &[Output]) -> Vec<&'static str> {
        out.iter()
            .filter_map(|o| match o {
                Output::Note(Note::Count { name, .. }) => Some(*name),
                _ => None,
            })
            .collect()
    }

    fn observation(out: &[Output]) -> Option<&Observation> {
        out.iter().find_map(|o| match o {
            Output::Observation(obs) => Some(obs),
            _ => None,
        })
    }

    fn transform(parent: &str, child: &str, t: [f64; 3], yaw: f64) -> TransformStamped {
        let q = frame::yaw_to_ros_quaternion(yaw);
        TransformStamped {
            header: Header {
                stamp: Time::default(),
                frame_id: parent.into(),
            },
            child_frame_id: child.into(),
            transform: Transform {
                translation: Vector3 {
                    x: t[0],
                    y: t[1],
                    z: t[2],
                },
                rotation: Quaternion {
                    x: q[0],
                    y: q[1],
                    z: q[2],
                    w: q[3],
                },
            },
        }
    }

    #[test]
    fn the_pose_from_tf_is_map_to_odom_then_odom_to_base_link() {
        let (m, (labels, recs)) = (map(), words());
        let words = Vocabulary {
            labels: &labels,
            receptacles: &recs,
        };
        let settings = BridgeSettings {
            pose_source: crate::settings::PoseSource::Tf,
            ..Default::default()
        };
        let mut core =
            BridgeCore::new("r1", "/robot1", "FloorPlan1", settings, &m, words, motion());
        let tf = |ts: Vec<TransformStamped>| TFMessage { transforms: ts };
        // Odometry alone is no pose in the map.
        let out = core.on_transforms(
            at_s(0.0),
            &tf(vec![transform(
                "robot1/odom",
                "robot1/base_link",
                [1.0, 0.0, 0.0],
                0.0,
            )]),
        );
        assert!(out.is_empty() && core.pose.is_none(), "{out:?}");
        // map -> odom turned a quarter, odom -> base_link 1 m ahead: the robot at (1, 1).
        let out = core.on_transforms(
            at_s(0.1),
            &tf(vec![transform(
                "map",
                "robot1/odom",
                [1.0, 0.0, 0.0],
                FRAC_PI_2,
            )]),
        );
        assert!(out.contains(&Output::Alive(true)), "{out:?}");
        let p = core.pose.expect("a pose").1.translation.vector;
        let want = frame::point_from_ros([1.0, 1.0, 0.0]);
        assert!((p - Vector3N::from(want)).norm() < 1e-9, "{p:?}");
        // Other robots' frames are not this one's; a NaN transform of its own is refused.
        let out = core.on_transforms(
            at_s(0.2),
            &tf(vec![
                transform("/r2/odom", "/r2/base_link", [5.0, 5.0, 0.0], 0.0),
                transform(
                    "robot1/odom",
                    "/robot1/base_link",
                    [f64::NAN, 0.0, 0.0],
                    0.0,
                ),
            ]),
        );
        assert_eq!(counts(&out), vec!["rejected.ros2_bad_pose"]);
        assert!((core.pose.unwrap().1.translation.vector - Vector3N::from(want)).norm() < 1e-9);
        // Driving: odometry moves it to waypoint 1 (ROS x = 2) and it arrives and looks there.
        let out = core.on_task_event(
            at_s(0.3),
            KEY,
            &TaskEvent::Assigned(TaskSpec {
                start_waypoints: vec![1],
                ..spec()
            }),
        );
        assert!(
            matches!(&out[0], Output::Goal(g) if g.pose.position.x == 2.0),
            "{out:?}"
        );
        core.on_transforms(
            at_s(0.4),
            &tf(vec![
                transform("map", "odom", [0.0, 0.0, 0.0], 0.0),
                transform("odom", "base_link", [2.0, 0.0, 0.0], 0.0),
            ]),
        );
        let out = core.on_timer(at_s(2.0));
        let obs = observation(&out).expect("the look at waypoint 1");
        assert_eq!(obs.waypoint, 1);
    }

    #[test]
    fn a_step_is_a_goal_an_arrival_a_look_and_an_observation() {
        let (m, (labels, recs)) = (map(), words());
        let words = Vocabulary {
            labels: &labels,
            receptacles: &recs,
        };
        let mut core = BridgeCore::new(
            "r1",
            "/robot1",
            "FloorPlan1",
            BridgeSettings::default(),
            &m,
            words,
            motion(),
        );
        // The first pose makes the robot alive.
        assert!(core
            .on_pose(at_s(0.0), &pose_at(0.0, 0.0))
            .contains(&Output::Alive(true)));
        // Assigned at waypoint 0 where it stands: a goal there, and it has arrived.
        let out = core.on_task_event(at_s(0.1), KEY, &TaskEvent::Assigned(spec()));
        assert!(matches!(&out[0], Output::Goal(g) if g.pose.position.x == 0.0));
        // Its look: a mug on the counter near waypoint 0, high enough in score.
        let out = core.on_detections(
            at_s(0.2),
            &boxes(&[
                ("Mug", 0.9, [0.3, 0.2, 0.95], "map"),
                ("CounterTop", 0.8, [0.3, 0.2, 0.9], "map"),
            ]),
        );
        assert!(counts(&out).is_empty(), "{out:?}");
        assert_eq!(core.next_deadline(), Some(at_s(0.6)));
        let out = core.on_timer(at_s(0.6));
        let obs = observation(&out).expect("an observation");
        assert_eq!(obs.step, 0);
        assert_eq!(obs.observation, TargetObservation::Detected);
        let Some(Output::Perception(p)) = out.first() else {
            panic!("{out:?}")
        };
        assert_eq!(p.objects.len(), 2);
        // The mug is on the counter, by the simulated scenes' rule.
        assert_eq!(p.relations.len(), 1);
        assert_eq!(p.relations[0].predicate, "on");

        // A Go to waypoint 1: a goal 2 m along ROS x; no observation until it arrives.
        let cmd = Command {
            task_id: "t1".into(),
            robot_id: "r1".into(),
            step: 1,
            action: Action::Go(1),
            belief: vec![0.2, 0.4, 0.4],
            biased: false,
        };
        assert!(core.check_command(&cmd).is_ok());
        let out = core.on_command(at_s(1.0), "k", &cmd);
        assert!(matches!(&out[0], Output::Goal(g) if (g.pose.position.x - 2.0).abs() < 1e-12));
        assert!(core.on_pose(at_s(1.5), &pose_at(1.0, 0.0)).is_empty());
        core.on_pose(at_s(2.0), &pose_at(1.9, 0.05));
        let out = core.on_timer(at_s(2.5));
        let obs = observation(&out).expect("an observation after the dwell");
        assert_eq!((obs.step, obs.waypoint), (1, 1));
        assert_eq!(obs.observation, TargetObservation::NotDetected);
        assert!((obs.cost - 2.0).abs() < 1e-12);
        // The same command again: the same observation again, no new goal.
        let again = core.on_command(at_s(3.0), "k", &cmd);
        assert!(matches!(&again[0], Output::Observation(o) if o == obs));
        // The task ends: its commands are counted, not executed.
        core.on_task_event(
            at_s(4.0),
            KEY,
            &TaskEvent::Ended(TaskOutcome {
                task_id: "t1".into(),
                reported_location: Some(0),
                total_cost: 3.0,
                steps: 2,
                reason: "reported".into(),
            }),
        );
        assert!(core
            .check_command(&Command {
                step: 2,
                ..cmd.clone()
            })
            .is_ok());
        assert_eq!(
            counts(&core.on_command(at_s(4.1), "k", &Command { step: 2, ..cmd })),
            ["commands_of_ended_tasks"]
        );
    }

    #[test]
    fn hostile_poses_and_boxes_are_counted_and_refused() {
        let (m, (labels, recs)) = (map(), words());
        let words = Vocabulary {
            labels: &labels,
            receptacles: &recs,
        };
        let mut core = BridgeCore::new(
            "r1",
            "/robot1",
            "FloorPlan1",
            BridgeSettings::default(),
            &m,
            words,
            motion(),
        );
        let mut nan = pose_at(0.0, 0.0);
        nan.pose.pose.position.x = f64::NAN;
        assert!(counts(&core.on_pose(at_s(0.0), &nan)).contains(&"rejected.ros2_bad_pose"));
        let mut scaled = pose_at(0.0, 0.0);
        scaled.pose.pose.orientation.w = 3.0;
        assert!(counts(&core.on_pose(at_s(0.0), &scaled)).contains(&"rejected.ros2_bad_pose"));
        let mut odom = pose_at(0.0, 0.0);
        odom.header.frame_id = "odom".into();
        assert!(counts(&core.on_pose(at_s(0.0), &odom)).contains(&"rejected.ros2_unknown_frame"));
        // None of them made the robot alive.
        assert_eq!(core.next_deadline(), None);
        core.on_pose(at_s(0.1), &pose_at(0.0, 0.0));
        core.on_task_event(at_s(0.1), KEY, &TaskEvent::Assigned(spec()));
        let out = core.on_detections(
            at_s(0.2),
            &boxes(&[
                ("Dragon", 0.9, [0.3, 0.2, 0.9], "map"),
                ("Mug", 0.9, [0.3, 0.2, 0.9], "camera_optical"),
                ("Mug", 0.9, [f64::INFINITY, 0.2, 0.9], "map"),
                ("Mug", 0.9, [0.3, 0.2, 0.9], "robot1/base_link"),
            ]),
        );
        assert_eq!(
            counts(&out),
            [
                "rejected.ros2_unknown_class",
                "rejected.ros2_unknown_frame",
                "rejected.ros2_bad_pose"
            ]
        );
        // The box in the robot's body frame is placed with its pose, and kept.
        let out = core.on_timer(at_s(1.0));
        let Some(Output::Perception(p)) = out.first() else {
            panic!("{out:?}")
        };
        assert_eq!(p.objects.len(), 1);
    }

    #[test]
    fn a_robot_that_does_not_arrive_is_stuck_and_a_silent_one_is_gone() {
        let (m, (labels, recs)) = (map(), words());
        let words = Vocabulary {
            labels: &labels,
            receptacles: &recs,
        };
        let settings = BridgeSettings {
            goal_timeout_s: 10.0,
            robot_lost_s: 3.0,
            ..BridgeSettings::default()
        };
        let mut core =
            BridgeCore::new("r1", "/robot1", "FloorPlan1", settings, &m, words, motion());
        core.on_pose(at_s(0.0), &pose_at(4.0, 0.0));
        core.on_task_event(at_s(0.0), KEY, &TaskEvent::Assigned(spec()));
        // Poses keep coming, far from the goal.
        for k in 1..10 {
            assert!(core.on_pose(at_s(k as f64), &pose_at(4.0, 0.0)).is_empty());
        }
        let out = core.on_pose(at_s(10.5), &pose_at(4.0, 0.0));
        assert!(out.contains(&Output::Alive(false)), "{out:?}");
        // A stuck robot stays out of the task.
        assert!(!core
            .on_pose(at_s(11.0), &pose_at(0.0, 0.0))
            .contains(&Output::Alive(true)));

        let quiet_words = Vocabulary {
            labels: &labels,
            receptacles: &recs,
        };
        let mut quiet = BridgeCore::new(
            "r2",
            "/robot2",
            "FloorPlan1",
            BridgeSettings::default(),
            &m,
            quiet_words,
            motion(),
        );
        quiet.on_pose(at_s(0.0), &pose_at(0.0, 0.0));
        assert_eq!(quiet.next_deadline(), Some(at_s(5.0)));
        assert!(quiet.on_timer(at_s(5.0)).contains(&Output::Alive(false)));
        assert!(quiet
            .on_pose(at_s(6.0), &pose_at(0.0, 0.0))
            .contains(&Output::Alive(true)));
    }
}
