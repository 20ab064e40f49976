//! What a task plans on, and the solve that makes it: blocking CPU work that the core asks for
//! ([`PlanRequest`]) and its adapter runs off the decision path (`crate::solve`), or a
//! simulator runs in line.

use crate::{Maps, PolicyError};
use nalgebra::Point3;
use sarp_agent::{predefined_route, HierarchicalPlan, Plan};
use sarp_world::{SearchMap, TaskScene};
use std::sync::Arc;

/// What a task plans on: the plan, the positions of its locations (where inference looks for
/// `lambda`), and the predefined tour from each start.
pub struct TaskMap {
    pub plan: Arc<dyn Plan>,
    pub positions: Vec<Point3<f64>>,
    pub routes: Box<dyn Fn(usize) -> Vec<usize> + Send>,
}

/// A new task's solve: its map, its target's detector rates and the first robot's start.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanRequest {
    pub task_id: String,
    pub scene: String,
    pub target: String,
    pub start: usize,
}

impl PlanRequest {
    /// A floor plan's solved POMDP (for the first robot's start), or, on a building's bus name
    /// (`building:<rooms>:<seed>`), the building rebuilt by `Building::make` and its
    /// hierarchical plan with every room's policy solved now; on the site the policy holds
    /// (`site:<hash>`), the same hierarchical plan over the site's rooms. Blocking: solves.
    pub fn solve(&self, maps: &Maps) -> Result<TaskMap, PolicyError> {
        let (world, planner) = (&maps.world, &maps.planner);
        let q = planner.quantised_rates(&self.target);
        match TaskScene::resolve(world, &self.scene)? {
            TaskScene::Building { building, map, .. } => {
                let map = Arc::new(map);
                let rooms = building.room_waypoints(world)?;
                let plan = HierarchicalPlan::new(map.clone(), rooms, planner.clone(), q)?;
                plan.solve_all()?;
                let positions = map.positions();
                Ok(TaskMap {
                    plan: Arc::new(plan),
                    positions,
                    routes: Box::new(move |s| predefined_route(&*map, s)),
                })
            }
            // A site plans as a building does: its rooms' policies keyed by the site's name.
            TaskScene::Site { map: site, .. } => {
                let map = Arc::new(site.map.clone());
                let plan =
                    HierarchicalPlan::new(map.clone(), site.rooms.clone(), planner.clone(), q)?;
                plan.solve_all()?;
                let positions = map.positions();
                Ok(TaskMap {
                    plan: Arc::new(plan),
                    positions,
                    routes: Box::new(move |s| predefined_route(&*map, s)),
                })
            }
            TaskScene::FloorPlan { name, waypoints } => {
                let waypoints = waypoints.clone();
                let solved = planner.policy(name, &waypoints, q, self.start)?;
                Ok(TaskMap {
                    plan: solved,
                    positions: waypoints.positions.clone(),
                    routes: Box::new(move |s| predefined_route(&waypoints, s)),
                })
            }
        }
    }
}
