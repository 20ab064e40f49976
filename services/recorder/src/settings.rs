//! What a recording is told: its file, its keys, its chunks and flushes, its Foxglove topics,
//! and what the binary does when its file is there already.

use std::path::PathBuf;
use std::sync::Arc;

/// What the recorder binary does when its `--out` file is already there.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum IfExists {
    /// Keep it and write the first free `<stem>.<n>.<ext>` beside it (`demo.mcap` ->
    /// `demo.1.mcap`): a recorder restarted after a crash never destroys what the one before
    /// it wrote.
    #[default]
    Number,
    /// Replace it.
    Overwrite,
    /// Refuse to start.
    Fail,
}

/// How often a recorder closes its open chunk by default.
pub const DEFAULT_FLUSH_INTERVAL: std::time::Duration = std::time::Duration::from_secs(1);

/// Options of one recording.
#[derive(Debug, Clone)]
pub struct RecorderOptions {
    pub out: PathBuf,
    /// Key expressions to record (data and liveliness). Default: `sarp/**`.
    pub keys: Vec<String>,
    pub chunk_size: u64,
    /// Close the open chunk at least this often (zero: only when it is full), so a killed
    /// recorder loses at most this much of a quiet fleet's traffic, not a whole chunk's worth.
    pub flush_interval: std::time::Duration,
    /// Also write the Foxglove topics (`sarp_mcap::foxglove`) next to the raw channels; with
    /// a world, `/map` too. The raw channels are the same either way.
    pub foxglove: Option<FoxgloveOptions>,
    /// Also write the ROS 2 topics (`sarp_mcap::ros2`: CDR with `ros2msg` schemas, as a
    /// rosbag2 MCAP holds them) next to the raw channels; the world places goals and waypoints
    /// (the same options as the Foxglove topics'). The raw channels are the same either way.
    pub ros2: Option<FoxgloveOptions>,
}

/// What the live Foxglove (and ROS 2) topics need beyond the messages.
#[derive(Clone, Default)]
pub struct FoxgloveOptions {
    /// The world the task's scene is drawn from (`/map`); none: no `/map`.
    pub world: Option<Arc<sarp_world::World>>,
}

impl std::fmt::Debug for FoxgloveOptions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FoxgloveOptions")
            .field("world", &self.world.is_some())
            .finish()
    }
}

impl RecorderOptions {
    pub fn new(out: impl Into<PathBuf>) -> Self {
        Self {
            out: out.into(),
            keys: vec!["sarp/**".into()],
            chunk_size: sarp_mcap::writer::DEFAULT_CHUNK_SIZE,
            flush_interval: DEFAULT_FLUSH_INTERVAL,
            foxglove: None,
            ros2: None,
        }
    }
}
