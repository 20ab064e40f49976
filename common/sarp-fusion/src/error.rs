//! Fusion errors. A rejected input leaves the graph unchanged.

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FusionError {
    #[error("fusion config: {0}")]
    BadConfig(String),
    #[error("local graph {robot}#{seq}: {problem}")]
    BadLocalGraph {
        robot: String,
        seq: u64,
        problem: String,
    },
    #[error("delta gap: the graph is at version {have} but the delta starts from {base}; fetch a snapshot")]
    Gap { have: u64, base: u64 },
    #[error("inconsistent {what} at version {version}: {problem}")]
    Inconsistent {
        what: &'static str,
        version: u64,
        problem: String,
    },
}
