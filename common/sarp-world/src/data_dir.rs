//! Where the read-only real data lives. The project keeps data out of the repo, so every tool
//! finds it the same way: an explicit flag, then `SARP_DATA_DIR`, then `../shared/data` relative to
//! the current directory (the repo root).

use crate::error::WorldError;
use std::path::{Path, PathBuf};

/// The layouts file name inside the data directory.
pub const LAYOUTS_FILE: &str = "ithor_alfred_layouts.json.gz";
/// The ALFRED trial placements file name inside the data directory.
pub const PLACEMENTS_FILE: &str = "alfred_trials_scene_init.jsonl.gz";

/// A data directory that exists and holds the layouts file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DataDir(PathBuf);

impl DataDir {
    /// Uses the first of flag, `SARP_DATA_DIR` (when set and not empty), `../shared/data` that is
    /// given; it must be a directory containing [`LAYOUTS_FILE`]. An explicit flag or variable
    /// that is wrong is an error naming it, never a silent fallback, so a typo is noticed.
    pub fn resolve(flag: Option<PathBuf>) -> Result<Self, WorldError> {
        let mut tried = Vec::new();
        if let Some(p) = flag {
            return Self::check(p, "--data-dir", &mut tried)
                .ok_or(WorldError::DataDirNotFound { tried });
        }
        if let Some(env) = std::env::var_os("SARP_DATA_DIR").filter(|v| !v.is_empty()) {
            return Self::check(PathBuf::from(env), "SARP_DATA_DIR", &mut tried)
                .ok_or(WorldError::DataDirNotFound { tried });
        }
        Self::check(PathBuf::from("../shared/data"), "default", &mut tried)
            .ok_or(WorldError::DataDirNotFound { tried })
    }

    fn check(p: PathBuf, origin: &str, tried: &mut Vec<(PathBuf, String)>) -> Option<Self> {
        if p.join(LAYOUTS_FILE).is_file() {
            Some(Self(p))
        } else {
            let why = if p.is_dir() {
                format!("{origin}: no {LAYOUTS_FILE} in it")
            } else {
                format!("{origin}: not a directory")
            };
            tried.push((p, why));
            None
        }
    }

    /// A data directory without checks (tests with synthetic files).
    pub fn new_unchecked(p: impl Into<PathBuf>) -> Self {
        Self(p.into())
    }

    pub fn path(&self) -> &Path {
        &self.0
    }

    pub fn layouts(&self) -> PathBuf {
        self.0.join(LAYOUTS_FILE)
    }

    pub fn placements(&self) -> PathBuf {
        self.0.join(PLACEMENTS_FILE)
    }
}

/// Opens a file, transparently gunzipping it when it starts with the gzip magic bytes (so a
/// user's own placements may be plain or compressed whatever its name).
pub(crate) fn open_maybe_gz(path: &Path) -> Result<Box<dyn std::io::BufRead>, WorldError> {
    use std::io::BufRead;
    let io = |source| WorldError::Io {
        path: path.to_path_buf(),
        source,
    };
    let file = std::fs::File::open(path).map_err(io)?;
    let mut reader = std::io::BufReader::new(file);
    let gz = reader.fill_buf().map_err(io)?.starts_with(&[0x1f, 0x8b]);
    Ok(if gz {
        Box::new(std::io::BufReader::new(
            flate2::bufread::MultiGzDecoder::new(reader),
        ))
    } else {
        Box::new(reader)
    })
}

/// A text file read whole, gunzipped when it is compressed ([`open_maybe_gz`]); an error names
/// the path (a file that is not UTF-8 too).
pub fn read_text_maybe_gz(path: &Path) -> Result<String, WorldError> {
    use std::io::Read;
    let mut text = String::new();
    open_maybe_gz(path)?
        .read_to_string(&mut text)
        .map_err(|source| WorldError::Io {
            path: path.to_path_buf(),
            source,
        })?;
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wrong_flag_is_an_error_naming_the_path() {
        let err = DataDir::resolve(Some(PathBuf::from("/nonexistent/sarp-data"))).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("/nonexistent/sarp-data"), "{msg}");
        assert!(msg.contains("--data-dir"), "{msg}");
    }

    #[test]
    fn a_directory_without_layouts_is_rejected() {
        let dir = std::env::temp_dir();
        let err = DataDir::resolve(Some(dir.clone())).unwrap_err();
        assert!(err.to_string().contains("no ithor_alfred_layouts"), "{err}");
    }
}
