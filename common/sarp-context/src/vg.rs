//! Visual Genome co-occurrence counts between AI2-THOR types as a count-only dataset source.
//!
//! The file (`vg_cooccurrence_ai2thor.json.gz`, see the data dir's PROVENANCE.md) holds, for two
//! class lists (`v108`, the default, and `v105`), a symmetric matrix `M` where `M[i][i]` is the
//! number of VG images containing class `i` and `M[i][j]` the number containing both. There are
//! no predicates and no image list, so:
//!
//! - "images containing v, v' and epsilon" reads as "images containing v and v'"
//!   ([`CooccurrenceCounts::has_predicates`] is false, and CALC phi then treats every edge as a
//!   co-occurrence edge: see [`crate::calc_phi`] for how `phi00` is read).
//! - The number of images `N` is not recorded. It is only needed for "neither v nor v'" counts.
//!   [`TotalImages::VisualGenome`] (the default) uses 108,077, the image count of the VG release
//!   the paper cites ("round 108K images"), raised to the largest diagonal entry if that were
//!   bigger, since N can never be below it. [`TotalImages::MaxDiagonal`] (a strict lower bound)
//!   and [`TotalImages::Fixed`] are selectable.
//! - Labels not in the class list have count 0 (CALC phi's pseudo-count then gives a flat
//!   potential for pairs, and the prior for negations).

use std::collections::HashMap;
use std::io::Read;
use std::path::Path;

use serde::Deserialize;

use crate::dataset::CooccurrenceCounts;

/// Which class table of the file to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum VgTable {
    #[default]
    V108,
    V105,
}

impl VgTable {
    fn key(self) -> &'static str {
        match self {
            VgTable::V108 => "v108",
            VgTable::V105 => "v105",
        }
    }
}

/// How to choose the unknown total image count `N`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TotalImages {
    /// max(108,077, largest diagonal entry).
    #[default]
    VisualGenome,
    /// The largest diagonal entry (the most frequent class's image count).
    MaxDiagonal,
    /// A given count, raised to the largest diagonal entry if smaller.
    Fixed(u64),
}

/// Number of images in Visual Genome v1.2/v1.4 (the paper: "round 108K images").
pub const VISUAL_GENOME_IMAGES: u64 = 108_077;

#[derive(Debug, thiserror::Error)]
pub enum VgError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("VG co-occurrence JSON: {0}")]
    Json(#[from] serde_json::Error),
    #[error("VG co-occurrence file has no table `{0}`")]
    MissingTable(&'static str),
    #[error("table {table}: field `{field}`: {message}")]
    Shape {
        table: &'static str,
        field: &'static str,
        message: String,
    },
}

#[derive(Deserialize)]
struct RawTable {
    ai2thor_types: Vec<String>,
    counts: Vec<Vec<u64>>,
}

/// The VG co-occurrence matrix of one class table.
#[derive(Debug, Clone)]
pub struct VgCooccurrence {
    index: crate::FastMap<String, usize>,
    types: Vec<String>,
    counts: Vec<Vec<u64>>,
    total: u64,
}

impl VgCooccurrence {
    /// Reads the gzipped JSON file.
    pub fn load(path: &Path, table: VgTable, total: TotalImages) -> Result<Self, VgError> {
        let file = std::fs::File::open(path).map_err(|source| VgError::Io {
            path: path.display().to_string(),
            source,
        })?;
        let mut text = String::new();
        flate2::read::GzDecoder::new(file)
            .read_to_string(&mut text)
            .map_err(|source| VgError::Io {
                path: path.display().to_string(),
                source,
            })?;
        Self::from_json(&text, table, total)
    }

    /// Parses the (decompressed) JSON document.
    pub fn from_json(text: &str, table: VgTable, total: TotalImages) -> Result<Self, VgError> {
        let mut doc: HashMap<String, serde_json::Value> = serde_json::from_str(text)?;
        let key = table.key();
        let raw: RawTable =
            serde_json::from_value(doc.remove(key).ok_or(VgError::MissingTable(key))?)?;
        let n = raw.ai2thor_types.len();
        if raw.counts.len() != n {
            return Err(VgError::Shape {
                table: key,
                field: "counts",
                message: format!("{} rows for {n} types", raw.counts.len()),
            });
        }
        if let Some((i, row)) = raw.counts.iter().enumerate().find(|(_, r)| r.len() != n) {
            return Err(VgError::Shape {
                table: key,
                field: "counts",
                message: format!("row {i} has {} entries, expected {n}", row.len()),
            });
        }
        let mut index = crate::FastMap::default();
        for (i, t) in raw.ai2thor_types.iter().enumerate() {
            if index.insert(t.clone(), i).is_some() {
                return Err(VgError::Shape {
                    table: key,
                    field: "ai2thor_types",
                    message: format!("duplicate type {t}"),
                });
            }
        }
        let max_diag = (0..n).map(|i| raw.counts[i][i]).max().unwrap_or(0);
        let total = match total {
            TotalImages::VisualGenome => VISUAL_GENOME_IMAGES.max(max_diag),
            TotalImages::MaxDiagonal => max_diag,
            TotalImages::Fixed(x) => x.max(max_diag),
        };
        Ok(Self {
            index,
            types: raw.ai2thor_types,
            counts: raw.counts,
            total,
        })
    }

    /// The AI2-THOR types of the table, in file order.
    pub fn types(&self) -> &[String] {
        &self.types
    }
}

impl CooccurrenceCounts for VgCooccurrence {
    fn total_images(&self) -> u64 {
        self.total
    }
    fn label_count(&self, v: &str) -> u64 {
        self.index.get(v).map_or(0, |&i| self.counts[i][i])
    }
    fn pair_count(&self, v: &str, w: &str) -> u64 {
        match (self.index.get(v), self.index.get(w)) {
            // Never more than either label alone, whatever the file says.
            (Some(&i), Some(&j)) => self.counts[i][j]
                .min(self.counts[i][i])
                .min(self.counts[j][j]),
            _ => 0,
        }
    }
    fn triplet_count(&self, s: &str, _p: &str, o: &str) -> u64 {
        self.pair_count(s, o)
    }
    fn has_predicates(&self) -> bool {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn data_dir() -> std::path::PathBuf {
        sarp_testkit::data_dir()
    }

    #[test]
    fn reads_the_real_file() {
        let path = data_dir().join("vg_cooccurrence_ai2thor.json.gz");
        let vg = VgCooccurrence::load(&path, VgTable::V108, TotalImages::default()).unwrap();
        assert_eq!(vg.types().len(), 108);
        // PROVENANCE.md example: counts[apple][apple] = 824, counts[apple][bowl] = 169.
        assert_eq!(vg.label_count("Apple"), 824);
        assert_eq!(vg.pair_count("Apple", "Bowl"), 169);
        assert_eq!(vg.triplet_count("Apple", "on", "Bowl"), 169);
        assert_eq!(vg.total_images(), VISUAL_GENOME_IMAGES);
        let max = VgCooccurrence::load(&path, VgTable::V108, TotalImages::MaxDiagonal).unwrap();
        assert_eq!(max.total_images(), 20_241); // "window", per PROVENANCE.md
        let v105 = VgCooccurrence::load(&path, VgTable::V105, TotalImages::default()).unwrap();
        assert_eq!(v105.types().len(), 105);
    }

    #[test]
    fn rejects_bad_shapes() {
        let bad = r#"{"v108":{"ai2thor_types":["A","B"],"counts":[[1,0],[0]]}}"#;
        let err = VgCooccurrence::from_json(bad, VgTable::V108, TotalImages::default());
        assert!(matches!(
            err,
            Err(VgError::Shape {
                field: "counts",
                ..
            })
        ));
        let missing = r#"{"v108":{"ai2thor_types":[],"counts":[]}}"#;
        assert!(matches!(
            VgCooccurrence::from_json(missing, VgTable::V105, TotalImages::default()),
            Err(VgError::MissingTable("v105"))
        ));
    }
}
