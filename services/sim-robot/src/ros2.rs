//! A simulated robot that speaks only ROS 2 (`sim-robot --ros2`), as a Nav2 robot with a 3-D
//! detector does under rmw_zenoh: it takes goals on `/<ns>/goal_pose`, drives to them at a set
//! speed, publishes its pose on `/<ns>/amcl_pose` at a set rate and, standing at a waypoint,
//! the boxes of its simulated detector on `/<ns>/detections` (in the `map` frame). It knows
//! nothing of sarp's keys: `ros2-bridge` stands in for it on the sarp side.
//!
//! Its images are `sarp_sim::SimRobot`'s (the same detector, scenes and seed streams as a
//! `sim-robot` of the same task); it always arrives (motion succeeds), and goes to any waypoint
//! along the map's adjacency.
//!
//! [`Ros2SimCore`] decides (goal in, pose and boxes out, on the time it is given);
//! [`run`] connects it to a session.

use crate::{SimRobotError, SimWorld};
use nalgebra::Point3;
use sarp_bus::core::{Clock, Now};
use sarp_bus::ros2::Ros2Node;
use sarp_bus::Bus;
use sarp_ros2::frame;
use sarp_ros2::keys::Qos;
use sarp_ros2::msg::builtin_interfaces::Time;
use sarp_ros2::msg::geometry_msgs::{
    Point, Pose, PoseStamped, PoseWithCovariance, PoseWithCovarianceStamped, Quaternion,
};
use sarp_ros2::msg::std_msgs::Header;
use sarp_ros2::msg::vision_msgs::{Detection3D, Detection3DArray};
use sarp_sim::{robot_seed, Motion, SimRobot};
use sarp_wire::TaskSpec;
use sarp_world::{Scene, SearchMap};
use std::time::Duration;

/// How the simulated ROS 2 robot moves and talks.
#[derive(Debug, Clone, PartialEq)]
pub struct Ros2SimSettings {
    pub robot_id: String,
    /// Its ROS namespace, `/robot1`.
    pub namespace: String,
    /// Driving speed (m/s).
    pub speed_mps: f64,
    /// Pose (and, standing, boxes) messages per second.
    pub rate_hz: f64,
    pub domain: u32,
}

impl Ros2SimSettings {
    /// 5 m/s and 20 Hz: fast enough for tests and demos, slow enough to be seen moving.
    pub fn new(robot_id: &str, namespace: &str) -> Self {
        Self {
            robot_id: robot_id.into(),
            namespace: namespace.into(),
            speed_mps: 5.0,
            rate_hz: 20.0,
            domain: 0,
        }
    }
}

/// A drive under way: from, to, when it started and how long it takes.
#[derive(Debug, Clone, Copy)]
struct Drive {
    from: Point3<f64>,
    to: usize,
    start: Now,
    takes: Duration,
}

/// The robot's decisions: where it is, where it drives, what it sees.
pub struct Ros2SimCore<'a, M: SearchMap> {
    robot: SimRobot<'a, M>,
    map: &'a M,
    speed_mps: f64,
    here: Point3<f64>,
    drive: Option<Drive>,
    /// The boxes of the look at the waypoint it stands at (published while it stands).
    boxes: Option<Detection3DArray>,
}

/// What the adapter publishes.
#[derive(Debug, Clone, PartialEq)]
pub enum Ros2SimOutput {
    Pose(Box<PoseWithCovarianceStamped>),
    Boxes(Detection3DArray),
}

fn header(now: Now) -> Header {
    Header {
        stamp: Time::from_nanos(now.as_nanos() as i64),
        frame_id: "map".into(),
    }
}

fn ros_point(p: &Point3<f64>) -> Point {
    Point::from_sarp(p.coords.into())
}

impl<'a, M: SearchMap> Ros2SimCore<'a, M> {
    /// Robot `index` of task `spec`, standing at its start waypoint, seeing `scenes`.
    pub fn new(
        sim: &'a SimWorld,
        scenes: Vec<&'a Scene>,
        map: &'a M,
        spec: &TaskSpec,
        index: usize,
        speed_mps: f64,
    ) -> Result<Self, SimRobotError> {
        let start = spec.start_waypoints.get(index).copied().unwrap_or(0) as usize;
        let mut motion = Motion::of(&sim.model.params(map, (1, 1), 0));
        motion.p_move = 1.0;
        let robot = SimRobot::in_rooms(
            &sim.detector,
            scenes,
            map,
            &spec.robots[index],
            &spec.target,
            start,
            robot_seed(spec.seed, index),
            motion,
        )?;
        Ok(Self {
            robot,
            map,
            speed_mps,
            here: map.position(start),
            drive: None,
            boxes: None,
        })
    }

    /// A goal: drive to the waypoint nearest its position (in the `map` frame).
    pub fn on_goal(&mut self, now: Now, goal: &PoseStamped) {
        let p = &goal.pose.position;
        let target = Point3::from(frame::point_from_ros([p.x, p.y, p.z]));
        let Some(to) = (0..self.map.len()).min_by(|&a, &b| {
            let d = |i| (self.map.position(i) - target).norm();
            d(a).total_cmp(&d(b))
        }) else {
            return;
        };
        self.here = self.position(now);
        let takes = Duration::from_secs_f64(
            self.map.distance_m(self.robot.at(), to).max(0.0) / self.speed_mps,
        );
        self.drive = Some(Drive {
            from: self.here,
            to,
            start: now,
            takes,
        });
        self.boxes = None;
    }

    /// Where the robot is at `now`: on the straight line of its drive.
    fn position(&self, now: Now) -> Point3<f64> {
        match self.drive {
            None => self.here,
            Some(d) => {
                let goal = self.map.position(d.to);
                let t = if d.takes.is_zero() {
                    1.0
                } else {
                    ((now - d.start).as_secs_f64() / d.takes.as_secs_f64()).min(1.0)
                };
                d.from + (goal - d.from) * t
            }
        }
    }

    /// A tick: a drive whose time is up arrives (the robot walks the map's adjacency there and
    /// looks); the pose goes out, and, standing, the boxes of its look.
    pub fn on_tick(&mut self, now: Now) -> Vec<Ros2SimOutput> {
        if let Some(d) = self.drive {
            if now >= d.start + d.takes {
                self.drive = None;
                self.walk_to(d.to);
                self.here = self.map.position(d.to);
                let g = self.robot.look();
                self.boxes = Some(boxes_of(&g, now));
            }
        }
        let p = self.position(now);
        let mut out = vec![Ros2SimOutput::Pose(Box::new(PoseWithCovarianceStamped {
            header: header(now),
            pose: PoseWithCovariance {
                pose: Pose {
                    position: ros_point(&p),
                    orientation: Quaternion::default(),
                },
                covariance: [0.0; 36],
            },
        }))];
        if let Some(b) = &self.boxes {
            out.push(Ros2SimOutput::Boxes(b.clone()));
        }
        out
    }

    /// Moves the simulated robot to `to` along the fewest adjacent hops.
    fn walk_to(&mut self, to: usize) {
        let n = self.map.len();
        let from = self.robot.at();
        let mut prev = vec![usize::MAX; n];
        let mut queue = std::collections::VecDeque::from([from]);
        prev[from] = from;
        while let Some(i) = queue.pop_front() {
            for j in self.map.neighbours(i) {
                if prev[j] == usize::MAX {
                    prev[j] = i;
                    queue.push_back(j);
                }
            }
        }
        if prev[to] == usize::MAX {
            return;
        }
        let mut path = vec![to];
        while *path.last().expect("a path") != from {
            let last = *path.last().expect("a path");
            path.push(prev[last]);
        }
        for &j in path.iter().rev().skip(1) {
            self.robot.go(j);
        }
    }
}

/// The boxes of a simulated image, in the `map` frame: one per detection, its label as the
/// class id, a 0.2 m cube.
fn boxes_of(g: &sarp_wire::LocalSceneGraph, now: Now) -> Detection3DArray {
    let detections = g
        .detections
        .iter()
        .enumerate()
        .map(|(k, d)| {
            let at = ros_point(&(g.pose * d.centroid_camera));
            let (score, id) = (f64::from(d.score), format!("{}-{k}", g.seq));
            Detection3D::single(header(now), &d.label, score, at, 0.2, id)
        })
        .collect();
    Detection3DArray {
        header: header(now),
        detections,
    }
}

/// Runs the robot on `bus` until `shutdown` fires.
#[allow(clippy::too_many_arguments)]
pub async fn run<M: SearchMap>(
    bus: &Bus,
    sim: &SimWorld,
    scenes: &[Scene],
    map: &M,
    spec: &TaskSpec,
    index: usize,
    settings: &Ros2SimSettings,
    shutdown: sarp_bus::service::Shutdown,
) -> Result<(), SimRobotError> {
    let node = Ros2Node::declare(bus, settings.domain, &settings.namespace, "sim_nav").await?;
    let goals = node
        .subscription::<PoseStamped>("goal_pose", Qos::DEFAULT)
        .await?;
    let poses = node
        .publisher::<PoseWithCovarianceStamped>("amcl_pose", Qos::DEFAULT)
        .await?;
    let boxes = node
        .publisher::<Detection3DArray>("detections", Qos::SENSOR_DATA)
        .await?;
    let mut core = Ros2SimCore::new(
        sim,
        scenes.iter().collect(),
        map,
        spec,
        index,
        settings.speed_mps,
    )?;
    let clock = Clock::start();
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / settings.rate_hz));
    loop {
        tokio::select! {
            g = goals.recv() => match g? {
                Ok((goal, _)) => core.on_goal(clock.now(), &goal),
                Err(why) => tracing::warn!(robot = settings.robot_id, "goal refused: {why}"),
            },
            _ = tick.tick() => {
                for o in core.on_tick(clock.now()) {
                    match o {
                        Ros2SimOutput::Pose(p) => poses.put(&p).await?,
                        Ros2SimOutput::Boxes(b) => boxes.put(&b).await?,
                    }
                }
            }
            _ = shutdown.wait() => break,
        }
    }
    Ok(())
}
