//! The one error type of the crate: every failure names the file, line or floor plan at fault.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    /// A building that cannot be made, read or used; the message names the room, door or file.
    #[error("building: {0}")]
    Building(String),
    #[error("data directory not found; tried: {}", tried.iter().map(|(p, why)| format!("{} ({why})", p.display())).collect::<Vec<_>>().join(", "))]
    DataDirNotFound { tried: Vec<(PathBuf, String)> },
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{source_name}: {message}")]
    BadLayouts {
        source_name: String,
        message: String,
    },
    #[error("{source_name} line {line}: {message}")]
    BadPlacementLine {
        source_name: String,
        line: usize,
        message: String,
    },
    #[error("{source_name} line {line}: unknown object type {object_type:?} (not in any floor plan's types{})", if *with_table { " nor in the object-types table; pass --skip-unknown-types to skip such objects" } else { "" })]
    UnknownObjectType {
        source_name: String,
        line: usize,
        object_type: String,
        /// Whether the object-types table was consulted too.
        with_table: bool,
    },
    #[error("{source_name}: {message}")]
    BadObjectTypes {
        source_name: String,
        message: String,
    },
    #[error("unknown floor plan {name:?}; valid ones include {}", examples.join(", "))]
    UnknownFloorPlan { name: String, examples: Vec<String> },
    #[error("floor plan {floor_plan} has no trial {trial}")]
    UnknownTrial { floor_plan: String, trial: String },
    /// A site file with problems; each names its line and field.
    #[error(transparent)]
    Site(#[from] crate::site::SiteError),
    /// A task for a site this process does not hold, or a site scene it cannot resolve.
    #[error("{0}")]
    SiteScene(String),
    #[error("writing dataset: {0}")]
    Write(#[source] std::io::Error),
}
