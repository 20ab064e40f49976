//! Where the context's counts come from (`docs/design.md` §5): local views generated from the
//! training floor plans (with predicates from the detector's geometry), or the Visual Genome
//! co-occurrence counts between AI2-THOR types (pairs only, as the paper's dataset).

use crate::dataset::{CooccurrenceCounts, SceneGraphDataset};
use crate::vg::VgCooccurrence;

/// The Visual Genome co-occurrence file of the data directory.
pub const VG_FILE: &str = "vg_cooccurrence_ai2thor.json.gz";

/// Which scene-graph dataset `D` to count from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum DatasetSource {
    /// Local views of the training floor plans, with predicates from the detector's geometry.
    #[default]
    Views,
    /// Visual Genome co-occurrence counts between AI2-THOR types (the paper's dataset; no
    /// predicates). What the project runs by default (`docs/design.md` §5 says why).
    Vg,
}

impl DatasetSource {
    pub const ALL: [DatasetSource; 2] = [DatasetSource::Views, DatasetSource::Vg];

    pub fn as_str(self) -> &'static str {
        match self {
            DatasetSource::Views => "views",
            DatasetSource::Vg => "vg",
        }
    }
}

impl std::str::FromStr for DatasetSource {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|d| d.as_str() == s)
            .ok_or_else(|| format!("unknown dataset {s:?}; expected views or vg"))
    }
}

impl std::fmt::Display for DatasetSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Where the context prior's counts come from by default: `D` from the training floor plans'
/// views, chosen on the training houses because it ranks the rooms of a building far better
/// than Visual Genome's counts, which stay the bias's default (`docs/results.md`, "The
/// context prior's dataset"). The evaluation, the inference service and the embedded system
/// all take it from here.
pub const DEFAULT_PRIOR_DATASET: DatasetSource = DatasetSource::Views;

/// The counts behind CALC phi, from either source.
#[derive(Debug, Clone)]
pub enum ContextData {
    Views(SceneGraphDataset),
    Vg(VgCooccurrence),
}

impl ContextData {
    /// The Visual Genome counts of a data directory ([`VG_FILE`], the v108 table, `N` as the
    /// paper's Visual Genome release).
    pub fn vg_from_dir(dir: &std::path::Path) -> Result<Self, crate::vg::VgError> {
        let vg = VgCooccurrence::load(
            &dir.join(VG_FILE),
            crate::vg::VgTable::default(),
            crate::vg::TotalImages::default(),
        )?;
        Ok(ContextData::Vg(vg))
    }

    pub fn source(&self) -> DatasetSource {
        match self {
            ContextData::Views(_) => DatasetSource::Views,
            ContextData::Vg(_) => DatasetSource::Vg,
        }
    }

    fn counts(&self) -> &dyn CooccurrenceCounts {
        match self {
            ContextData::Views(d) => d,
            ContextData::Vg(v) => v,
        }
    }
}

impl CooccurrenceCounts for ContextData {
    fn total_images(&self) -> u64 {
        self.counts().total_images()
    }
    fn label_count(&self, v: &str) -> u64 {
        self.counts().label_count(v)
    }
    fn pair_count(&self, v: &str, w: &str) -> u64 {
        self.counts().pair_count(v, w)
    }
    fn triplet_count(&self, s: &str, p: &str, o: &str) -> u64 {
        self.counts().triplet_count(s, p, o)
    }
    fn has_predicates(&self) -> bool {
        self.counts().has_predicates()
    }
}
