//! Why a recording could not start or finish.

use sarp_bus::BusError;
use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    #[error("{path} exists (--if-exists number writes beside it, overwrite replaces it)")]
    Exists { path: PathBuf },
    #[error("cannot create {path}")]
    Create {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot start the recording {path}")]
    Start {
        path: PathBuf,
        #[source]
        source: sarp_mcap::McapError,
    },
    #[error("cannot start the writer thread of {path}")]
    Thread {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{key:?} is not a key expression")]
    NotAKeyExpression {
        key: String,
        #[source]
        source: BusError,
    },
    #[error("subscribing to {key}")]
    Subscribe {
        key: String,
        #[source]
        source: BusError,
    },
    #[error("finishing {path}")]
    Finish {
        path: PathBuf,
        #[source]
        source: sarp_mcap::McapError,
    },
    #[error("finishing {path}: the writer thread panicked")]
    WriterPanicked { path: PathBuf },
}
