//! A directory of an experiment's results: made if missing, each file written whole, every
//! error naming the path it was about.

use crate::error::EvalError;
use std::path::{Path, PathBuf};

/// Where `write_all` puts an experiment's files.
pub(crate) struct ResultsDir<'a> {
    dir: &'a Path,
}

impl<'a> ResultsDir<'a> {
    /// The directory, created with its parents.
    pub(crate) fn create(dir: &'a Path) -> Result<Self, EvalError> {
        std::fs::create_dir_all(dir).map_err(|source| EvalError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        Ok(Self { dir })
    }

    /// The path of the file `name` in it.
    pub(crate) fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// Writes `text` as the file `name`.
    pub(crate) fn write(&self, name: &str, text: String) -> Result<(), EvalError> {
        let path = self.path(name);
        std::fs::write(&path, text).map_err(|source| EvalError::Io { path, source })
    }
}
