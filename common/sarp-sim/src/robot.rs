//! The simulated robot: where it is, its wheels (a `go` to a neighbour arrives with `p_move`)
//! and its camera (the simulated scene-graph network), each seeded by its own stream.

use crate::seed::{mix_seed, STREAM_IMAGE, STREAM_MOVE};
use nalgebra::{Translation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sarp_pomdp::target_search::TargetSearchParams;
use sarp_wire::LocalSceneGraph;
use sarp_world::{camera_pose, DetectorModel, Scene, SearchMap};

/// How the robot moves and what its actions cost: the same numbers as the POMDP's, so the
/// simulated world is the one the policy was planned for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    /// Probability that `go_j` to a neighbour arrives.
    pub p_move: f64,
    /// Cost of looking again where the robot stands (`go_i` at i).
    pub stay_cost: f64,
    /// Cost of a move of one unit distance.
    pub move_cost: f64,
    /// The unit distance, metres.
    pub unit_distance: f64,
}

impl Motion {
    /// The motion of a POMDP's parameters.
    pub fn of(params: &TargetSearchParams) -> Self {
        Self {
            p_move: params.p_move,
            stay_cost: params.stay_cost,
            move_cost: params.move_cost,
            unit_distance: params.unit_distance,
        }
    }

    /// The model's cost of going from `r` to `j` on `map`: the stay cost at `r` itself, the
    /// move cost per unit distance of the path otherwise (0 outside the map).
    pub fn cost<M: SearchMap>(&self, map: &M, r: usize, j: usize) -> f64 {
        if j == r {
            self.stay_cost
        } else if j < map.len() {
            self.move_cost * map.distance_m(r, j) / self.unit_distance
        } else {
            0.0
        }
    }
}

/// The outcome of one `go`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Move {
    pub moved: bool,
    /// The action's cost under the model.
    pub cost: f64,
    /// Metres travelled (0 when the robot stayed).
    pub distance_m: f64,
}

/// One simulated robot in one task.
pub struct SimRobot<'a, M: SearchMap> {
    detector: &'a DetectorModel,
    scenes: Vec<&'a Scene>,
    map: &'a M,
    id: String,
    target: String,
    at: usize,
    visits: Vec<u64>,
    moves: u64,
    images: u64,
    seed: u64,
    motion: Motion,
}

impl<'a, M: SearchMap> SimRobot<'a, M> {
    /// A robot `id` looking for objects of type `target`, standing at `start`.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        detector: &'a DetectorModel,
        scene: &'a Scene,
        map: &'a M,
        id: &str,
        target: &str,
        start: usize,
        seed: u64,
        motion: Motion,
    ) -> Result<Self, crate::SimError> {
        Self::in_rooms(detector, vec![scene], map, id, target, start, seed, motion)
    }

    /// A robot on a map of several rooms (a building): at location `i` its camera sees the
    /// scene of `i`'s room ([`SearchMap::frame`]), and its images carry poses in the map's
    /// frame.
    #[allow(clippy::too_many_arguments)]
    pub fn in_rooms(
        detector: &'a DetectorModel,
        scenes: Vec<&'a Scene>,
        map: &'a M,
        id: &str,
        target: &str,
        start: usize,
        seed: u64,
        motion: Motion,
    ) -> Result<Self, crate::SimError> {
        if scenes.is_empty() {
            return Err(crate::SimError::NoScenes);
        }
        if let Some(room) = (0..map.len())
            .map(|i| map.frame(i).0)
            .find(|&r| r >= scenes.len())
        {
            return Err(crate::SimError::NoScene {
                room,
                scenes: scenes.len(),
            });
        }
        if start >= map.len() {
            return Err(crate::SimError::Start {
                start,
                waypoints: map.len(),
            });
        }
        Ok(Self {
            detector,
            scenes,
            map,
            id: id.to_owned(),
            target: target.to_owned(),
            at: start,
            visits: vec![0; map.len()],
            moves: 0,
            images: 0,
            seed,
            motion,
        })
    }

    pub fn id(&self) -> &str {
        &self.id
    }

    /// The robot's waypoint.
    pub fn at(&self) -> usize {
        self.at
    }

    /// An image where the robot stands (the `k`-th there uses the stream `(seed, 3, w, k)`).
    pub fn look(&mut self) -> LocalSceneGraph {
        let w = self.at;
        let k = self.visits[w];
        self.visits[w] += 1;
        let mut rng = ChaCha8Rng::seed_from_u64(mix_seed(self.seed, &[STREAM_IMAGE, w as u64, k]));
        let (room, offset) = self.map.frame(w);
        let scene = self.scenes[room.min(self.scenes.len() - 1)];
        let at = self.map.position(w);
        let g = if offset == Vector3::zeros() {
            self.detector.observe(
                scene,
                &camera_pose(&at, 0.0),
                &self.id,
                self.images,
                &mut rng,
            )
        } else {
            // The room's scene is in the floor plan's frame: look there, then move the pose
            // into the building's (detections are in the camera's frame and stay as they are).
            let mut g = self.detector.observe(
                scene,
                &camera_pose(&(at - offset), 0.0),
                &self.id,
                self.images,
                &mut rng,
            );
            g.pose = Translation3::from(offset) * g.pose;
            g
        };
        self.images += 1;
        g
    }

    /// Executes `go_j`: a neighbour is reached with `p_move` (the `i`-th move uses the stream
    /// `(seed, 4, i)`), anything else leaves the robot where it is.
    pub fn go(&mut self, j: usize) -> Move {
        let r = self.at;
        let mut rng = ChaCha8Rng::seed_from_u64(mix_seed(self.seed, &[STREAM_MOVE, self.moves]));
        self.moves += 1;
        let u: f64 = rng.gen();
        let n = self.map.len();
        let adjacent = j < n && j != r && self.map.is_adjacent(r, j);
        let moved = adjacent && u < self.motion.p_move;
        if moved {
            self.at = j;
        }
        let cost = self.motion.cost(self.map, r, j);
        let d = if j != r && j < n && adjacent {
            self.map.distance_m(r, j)
        } else {
            0.0
        };
        Move {
            moved,
            cost,
            distance_m: if moved { d } else { 0.0 },
        }
    }

    /// Whether an image shows the target in the robot's current waypoint's region (the
    /// POMDP's observation).
    pub fn detected(&self, g: &LocalSceneGraph) -> bool {
        self.map.detected_at(g, &self.target, self.at)
    }
}
