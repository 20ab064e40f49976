//! The simulator's one error type.

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error(transparent)]
    World(#[from] sarp_world::WorldError),
    #[error("floor plan {floor_plan} has no object of type {target:?} that a waypoint sees; valid targets include {}", examples.join(", "))]
    UnknownTarget {
        floor_plan: String,
        target: String,
        examples: Vec<String>,
    },
    #[error("floor plan {0} has no trial placement (in the placements file) with a valid target")]
    NoTrials(String),
    #[error("floor plan {floor_plan} has no placement {placement}")]
    NoPlacement {
        floor_plan: String,
        placement: usize,
    },
    #[error("start waypoint {start} out of range ({waypoints} waypoints)")]
    Start { start: usize, waypoints: usize },
    #[error("scene-graph dataset: {0}")]
    Dataset(#[from] sarp_context::DatasetError),
    #[error("a simulated robot needs at least one room's scene")]
    NoScenes,
    #[error("the map has a location in room {room}, but only {scenes} rooms' scenes were given")]
    NoScene { room: usize, scenes: usize },
    #[error("building: {0}")]
    Building(String),
    #[error("a task needs at least one robot")]
    NoRobots,
}
