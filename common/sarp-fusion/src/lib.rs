//! The global scene graph (paper Sec. IV and V-C; `docs/design.md` §6): local scene graphs
//! from any number of robots fused into one graph of object instances, with versioned deltas
//! for followers.
//!
//! * [`graph`] holds [`GlobalGraph`]: fusion by instance hashing, deltas, snapshots, queries.
//! * [`fused`] holds [`FusedImages`]: which robots' images a follower's graph holds.
//! * [`error`] holds [`FusionError`].

pub mod error;
pub mod fused;
pub mod graph;
pub mod stamp;
mod tables;

pub use error::FusionError;
pub use fused::{FusedImages, FUSED_ROBOTS_KEPT};
pub use graph::{
    Applied, Followed, FusionConfig, GlobalGraph, MissForgetting, DEFAULT_CELL_SIZE_M,
    DEFAULT_MATCH_RADIUS_M, DEFAULT_VIEW_RANGE_M, MAX_DETECTIONS_PER_IMAGE, MAX_WORLD_COORDINATE_M,
};
pub use stamp::Stamp;
