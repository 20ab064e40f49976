//! The service's copy of the global graph: fusion's snapshot, then its deltas.

use sarp_fusion::{Followed, FusedImages, FusionConfig, FusionError, GlobalGraph};
use sarp_wire::{GraphDelta, GraphSnapshot, LikelihoodRequest};

/// A graph that follows fusion's deltas and re-syncs by snapshot.
pub struct Follower {
    pub graph: GlobalGraph,
    /// The images whose deltas the graph holds (a snapshot names none: after a re-sync a
    /// request waits for the images of later deltas, or its image wait).
    pub images: FusedImages,
    pub resyncs: u64,
}

impl Follower {
    pub fn new() -> Result<Self, FusionError> {
        Ok(Self {
            graph: GlobalGraph::new(FusionConfig::default())?,
            images: FusedImages::default(),
            resyncs: 0,
        })
    }

    /// Applies a delta, or says that a snapshot is needed (`sarp_fusion::GlobalGraph::follow`).
    pub fn apply(&mut self, d: &GraphDelta) -> Result<Followed, FusionError> {
        let followed = self.graph.follow(d)?;
        self.record_image(d);
        Ok(followed)
    }

    /// Notes `d`'s image as fused if the graph is now at least at `d`'s version.
    pub(crate) fn record_image(&mut self, d: &GraphDelta) {
        if self.graph.version() >= d.version {
            self.images.record_delta(d);
        }
    }

    /// Whether a request can be answered now: the graph is at its version and holds its
    /// images.
    pub fn ready_for(&self, req: &LikelihoodRequest) -> bool {
        req.min_graph_version <= self.graph.version()
            && req
                .images
                .iter()
                .all(|i| self.images.holds(&i.robot_id, i.seq))
    }

    /// Replaces the graph by the leader's snapshot if it is newer, or with `older_ok` (the
    /// leader restarted at an older version) whatever its version; says whether it did. The
    /// snapshot's content has passed `sarp_wire::Validate`; what the graph cannot be built
    /// from is the error.
    pub fn take_snapshot(
        &mut self,
        snapshot: &GraphSnapshot,
        older_ok: bool,
    ) -> Result<bool, FusionError> {
        if !older_ok && snapshot.version < self.graph.version() {
            return Ok(false);
        }
        self.graph = GlobalGraph::from_snapshot(snapshot, FusionConfig::default())?;
        self.resyncs += 1;
        Ok(true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures::request;
    use nalgebra::Isometry3;
    use sarp_wire::{LikelihoodKind, LocalSceneGraph};

    /// A request naming an image waits until the follower applied that image's delta (or a
    /// later image of its robot), not merely until its graph version.
    #[test]
    fn a_request_is_ready_once_its_images_are_fused() {
        let mut leader = GlobalGraph::new(FusionConfig::default()).unwrap();
        let image = |robot: &str, seq| LocalSceneGraph {
            robot_id: robot.into(),
            seq,
            stamp_ns: 0,
            pose: Isometry3::identity(),
            detections: vec![],
            relations: vec![],
        };
        let mut follower = Follower::new().unwrap();
        let mut req = request(LikelihoodKind::Bias);
        req.images = vec![sarp_wire::ImageRef {
            robot_id: "r1".into(),
            seq: 4,
        }];
        assert!(!follower.ready_for(&req));
        // An image with nothing in it changes no version, and is still fused.
        follower
            .apply(&leader.fuse(&image("r2", 4)).unwrap())
            .unwrap();
        assert!(!follower.ready_for(&req), "another robot's image");
        follower
            .apply(&leader.fuse(&image("r1", 3)).unwrap())
            .unwrap();
        assert!(!follower.ready_for(&req), "an earlier image of the robot");
        follower
            .apply(&leader.fuse(&image("r1", 5)).unwrap())
            .unwrap();
        assert!(
            follower.ready_for(&req),
            "a later image holds the earlier ones"
        );
        req.min_graph_version = follower.graph.version() + 1;
        assert!(!follower.ready_for(&req), "and the version still counts");
    }
}
