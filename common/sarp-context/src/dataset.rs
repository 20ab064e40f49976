//! The scene-graph dataset `D` (paper Section IV, Algorithm 2's input) and its count index.
//!
//! An image is a set of labels and a set of `(label, predicate, label)` triplets. CALC phi only ever
//! asks *how many images* satisfy a conjunction, so the dataset is stored inverted: one roaring
//! bitmap of image ids per label and one per triplet. A count is an intersection / difference of
//! the bitmaps named in the query, so its cost depends on the sizes of those bitmaps, never on the
//! images that contain none of the query's terms (a naive scan is O(#images) per query; see
//! `benches/calc_phi.rs` for the ratio on 100,000 images).
//!
//! Images are exchanged as JSON lines (`docs/dataset-format.md`), one [`ImageRecord`] per line, so
//! that the simulator and users can produce datasets with any language. A triplet's two labels are
//! always counted as labels of its image (an image that shows "Apple on CounterTop" shows both),
//! which keeps `#(v, v', epsilon) <= #(v, v')` and makes Algorithm 2's four cells partition `m`.
//!
//! The count-only interface [`CooccurrenceCounts`] is what CALC phi needs; both this index and the
//! Visual Genome co-occurrence matrix ([`crate::vg::VgCooccurrence`]) implement it.

use std::io::{BufRead, Write};
use std::path::Path;

use roaring::RoaringBitmap;
use serde::{Deserialize, Serialize};

/// A (subject label, predicate, object label) relation, as in a scene graph.
pub type Triplet = (String, String, String);

/// Errors while reading or writing a dataset file. Every parse error names its line.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("line {line}: {message}")]
    Parse { line: usize, message: String },
    #[error("dataset has more than u32::MAX images")]
    TooManyImages,
    #[error("writing dataset: {0}")]
    Write(#[source] std::io::Error),
}

/// Counts of images, the only thing CALC phi needs from a dataset.
///
/// A source that has no predicates (the Visual Genome pair matrix) reads "contains v, v' and
/// epsilon" as "contains v and v'" and says so through [`CooccurrenceCounts::has_predicates`].
pub trait CooccurrenceCounts {
    /// Total number of images `N`; only needed for counts that are purely negative ("neither v
    /// nor v'"). Count sources that do not know it document how they choose it.
    fn total_images(&self) -> u64;
    /// Number of images containing label `v`.
    fn label_count(&self, v: &str) -> u64;
    /// Number of images containing both `v` and `w` (`label_count(v)` when `v == w`).
    fn pair_count(&self, v: &str, w: &str) -> u64;
    /// Number of images containing the triplet `(s, p, o)`.
    fn triplet_count(&self, s: &str, p: &str, o: &str) -> u64;
    /// Whether triplet counts are real (else they are pair counts).
    fn has_predicates(&self) -> bool;
}

/// One line of the JSON-lines dataset format. `source`/`scene` are free-form provenance, kept by
/// the writer and ignored by the index.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ImageRecord {
    pub labels: Vec<String>,
    #[serde(default)]
    pub triplets: Vec<Triplet>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scene: Option<String>,
}

/// A conjunction over images: every `labels` and `triplets` present, no `without_*` present.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Query {
    pub labels: Vec<String>,
    pub without_labels: Vec<String>,
    pub triplets: Vec<Triplet>,
    pub without_triplets: Vec<Triplet>,
}

#[derive(Debug, Clone, Default)]
struct Interner {
    ids: crate::FastMap<String, u32>,
    names: Vec<String>,
}

impl Interner {
    fn intern(&mut self, s: &str) -> u32 {
        if let Some(&id) = self.ids.get(s) {
            return id;
        }
        let id = self.names.len() as u32;
        self.ids.insert(s.to_owned(), id);
        self.names.push(s.to_owned());
        id
    }
    fn get(&self, s: &str) -> Option<u32> {
        self.ids.get(s).copied()
    }
}

/// The scene-graph dataset with its inverted bitmap index.
#[derive(Debug, Clone, Default)]
pub struct SceneGraphDataset {
    labels: Interner,
    predicates: Interner,
    label_images: Vec<RoaringBitmap>,
    triplet_images: crate::FastMap<(u32, u32, u32), RoaringBitmap>,
    images: u32,
}

impl SceneGraphDataset {
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one image; labels and triplets may repeat (an image is a set). Returns its id.
    pub fn push_image(
        &mut self,
        labels: &[String],
        triplets: &[Triplet],
    ) -> Result<u32, DatasetError> {
        let id = self.images;
        self.images = self
            .images
            .checked_add(1)
            .ok_or(DatasetError::TooManyImages)?;
        let add_label = |ds: &mut Self, l: &str| -> u32 {
            let lid = ds.labels.intern(l);
            if lid as usize == ds.label_images.len() {
                ds.label_images.push(RoaringBitmap::new());
            }
            ds.label_images[lid as usize].insert(id);
            lid
        };
        for l in labels {
            add_label(self, l);
        }
        for (s, p, o) in triplets {
            let sid = add_label(self, s);
            let oid = add_label(self, o);
            let pid = self.predicates.intern(p);
            self.triplet_images
                .entry((sid, pid, oid))
                .or_default()
                .insert(id);
        }
        Ok(id)
    }

    pub fn from_records<'a>(
        records: impl IntoIterator<Item = &'a ImageRecord>,
    ) -> Result<Self, DatasetError> {
        let mut ds = Self::new();
        for r in records {
            ds.push_image(&r.labels, &r.triplets)?;
        }
        Ok(ds)
    }

    /// Reads a JSON-lines dataset (gzip-compressed if the name ends in `.gz`).
    pub fn load_jsonl(path: &Path) -> Result<Self, DatasetError> {
        let records = read_jsonl_file(path)?;
        Self::from_records(&records)
    }

    pub fn image_count(&self) -> u64 {
        u64::from(self.images)
    }

    /// Labels in first-seen order.
    pub fn labels(&self) -> &[String] {
        &self.labels.names
    }

    fn label_bitmap(&self, l: &str) -> Option<&RoaringBitmap> {
        self.labels.get(l).map(|id| &self.label_images[id as usize])
    }

    fn triplet_bitmap(&self, (s, p, o): &Triplet) -> Option<&RoaringBitmap> {
        let key = (
            self.labels.get(s)?,
            self.predicates.get(p)?,
            self.labels.get(o)?,
        );
        self.triplet_images.get(&key)
    }

    /// Number of images matching the conjunction. Work is proportional to the bitmaps named.
    pub fn count(&self, q: &Query) -> u64 {
        let mut pos: Vec<&RoaringBitmap> = Vec::new();
        for l in &q.labels {
            match self.label_bitmap(l) {
                Some(b) => pos.push(b),
                None => return 0,
            }
        }
        for t in &q.triplets {
            match self.triplet_bitmap(t) {
                Some(b) => pos.push(b),
                None => return 0,
            }
        }
        let neg: Vec<&RoaringBitmap> = q
            .without_labels
            .iter()
            .filter_map(|l| self.label_bitmap(l))
            .chain(
                q.without_triplets
                    .iter()
                    .filter_map(|t| self.triplet_bitmap(t)),
            )
            .collect();
        if pos.is_empty() {
            let mut union = RoaringBitmap::new();
            for b in neg {
                union |= b;
            }
            return self.image_count() - union.len();
        }
        pos.sort_by_key(|b| b.len());
        match (pos.len(), neg.len()) {
            (1, 0) => return pos[0].len(),
            (2, 0) => return pos[0].intersection_len(pos[1]),
            (1, 1) => return pos[0].len() - pos[0].intersection_len(neg[0]),
            _ => {}
        }
        let mut acc = pos[0].clone();
        for b in &pos[1..] {
            acc &= *b;
        }
        for b in neg {
            acc -= b;
        }
        acc.len()
    }
}

impl CooccurrenceCounts for SceneGraphDataset {
    fn total_images(&self) -> u64 {
        self.image_count()
    }
    fn label_count(&self, v: &str) -> u64 {
        self.label_bitmap(v).map_or(0, |b| b.len())
    }
    fn pair_count(&self, v: &str, w: &str) -> u64 {
        match (self.label_bitmap(v), self.label_bitmap(w)) {
            (Some(a), Some(b)) => a.intersection_len(b),
            _ => 0,
        }
    }
    fn triplet_count(&self, s: &str, p: &str, o: &str) -> u64 {
        self.triplet_bitmap(&(s.to_owned(), p.to_owned(), o.to_owned()))
            .map_or(0, |b| b.len())
    }
    fn has_predicates(&self) -> bool {
        true
    }
}

/// Parses JSON-lines records; blank lines are skipped, the first bad line is reported.
pub fn read_jsonl(reader: impl BufRead) -> Result<Vec<ImageRecord>, DatasetError> {
    let mut out = Vec::new();
    for (i, line) in reader.split(b'\n').enumerate() {
        let lineno = i + 1;
        let bytes = line.map_err(|e| DatasetError::Parse {
            line: lineno,
            message: format!("read error: {e}"),
        })?;
        let text = std::str::from_utf8(&bytes).map_err(|e| DatasetError::Parse {
            line: lineno,
            message: format!("not UTF-8: {e}"),
        })?;
        if text.trim().is_empty() {
            continue;
        }
        let rec: ImageRecord = serde_json::from_str(text).map_err(|e| DatasetError::Parse {
            line: lineno,
            message: format!("column {}: {e}", e.column()),
        })?;
        out.push(rec);
    }
    Ok(out)
}

/// Reads a JSON-lines file, transparently gunzipping `*.gz`.
pub fn read_jsonl_file(path: &Path) -> Result<Vec<ImageRecord>, DatasetError> {
    let io = |source| DatasetError::Io {
        path: path.display().to_string(),
        source,
    };
    let file = std::fs::File::open(path).map_err(io)?;
    if path.extension().is_some_and(|e| e == "gz") {
        read_jsonl(std::io::BufReader::new(flate2::read::GzDecoder::new(file)))
    } else {
        read_jsonl(std::io::BufReader::new(file))
    }
}

/// Writes records in the JSON-lines format read by [`read_jsonl`].
pub fn write_jsonl<'a>(
    mut writer: impl Write,
    records: impl IntoIterator<Item = &'a ImageRecord>,
) -> Result<(), DatasetError> {
    for r in records {
        serde_json::to_writer(&mut writer, r)
            .map_err(|e| DatasetError::Write(std::io::Error::other(e)))?;
        writer.write_all(b"\n").map_err(DatasetError::Write)?;
    }
    writer.flush().map_err(DatasetError::Write)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(x: &str) -> String {
        x.to_owned()
    }
    fn t(a: &str, p: &str, b: &str) -> Triplet {
        (s(a), s(p), s(b))
    }

    fn small() -> SceneGraphDataset {
        let mut d = SceneGraphDataset::new();
        d.push_image(
            &[s("Apple"), s("CounterTop")],
            &[t("Apple", "on", "CounterTop")],
        )
        .unwrap();
        d.push_image(&[s("Apple")], &[]).unwrap();
        d.push_image(&[s("Mug")], &[t("Mug", "on", "CounterTop")])
            .unwrap();
        d.push_image(&[], &[]).unwrap();
        d
    }

    #[test]
    fn counts_conjunctions_and_negations() {
        let d = small();
        assert_eq!(d.image_count(), 4);
        // Triplet labels become image labels: CounterTop is in images 0 and 2.
        assert_eq!(d.label_count("CounterTop"), 2);
        let q = |l: &[&str], nl: &[&str], tr: &[Triplet], nt: &[Triplet]| Query {
            labels: l.iter().map(|x| s(x)).collect(),
            without_labels: nl.iter().map(|x| s(x)).collect(),
            triplets: tr.to_vec(),
            without_triplets: nt.to_vec(),
        };
        assert_eq!(d.count(&q(&["Apple"], &[], &[], &[])), 2);
        assert_eq!(d.count(&q(&["Apple"], &["CounterTop"], &[], &[])), 1);
        assert_eq!(d.count(&q(&[], &["Apple", "Mug"], &[], &[])), 1);
        assert_eq!(d.count(&q(&[], &[], &[], &[])), 4);
        assert_eq!(
            d.count(&q(
                &["CounterTop"],
                &[],
                &[],
                &[t("Apple", "on", "CounterTop")]
            )),
            1
        );
        assert_eq!(
            d.count(&q(
                &["CounterTop", "Mug"],
                &["Apple"],
                &[t("Mug", "on", "CounterTop")],
                &[]
            )),
            1
        );
        assert_eq!(d.count(&q(&["Nothing"], &[], &[], &[])), 0);
        assert_eq!(d.count(&q(&["Apple"], &["Nothing"], &[], &[])), 2);
        assert_eq!(d.triplet_count("Apple", "on", "CounterTop"), 1);
        assert_eq!(d.triplet_count("CounterTop", "on", "Apple"), 0);
        assert_eq!(d.pair_count("Apple", "CounterTop"), 1);
    }

    #[test]
    fn jsonl_round_trip_and_line_errors() {
        let recs = vec![
            ImageRecord {
                labels: vec![s("Apple"), s("CounterTop")],
                triplets: vec![t("Apple", "on", "CounterTop")],
                source: Some(s("sim")),
                scene: Some(s("FloorPlan1")),
            },
            ImageRecord {
                labels: vec![s("Mug")],
                ..Default::default()
            },
        ];
        let mut buf = Vec::new();
        write_jsonl(&mut buf, &recs).unwrap();
        assert_eq!(read_jsonl(&buf[..]).unwrap(), recs);
        let example =
            br#"{"labels":["Apple","CounterTop"],"triplets":[["Apple","on","CounterTop"]]}"#;
        assert_eq!(read_jsonl(&example[..]).unwrap().len(), 1);

        let bad = b"{\"labels\":[\"A\"]}\n\n{\"labels\":[\"A\"],\"triplets\":[[\"A\",\"on\"]]}\n";
        match read_jsonl(&bad[..]) {
            Err(DatasetError::Parse { line, .. }) => assert_eq!(line, 3),
            other => panic!("expected a line-3 error, got {other:?}"),
        }
        // A gzipped file on disk, through the index.
        let path = std::env::temp_dir().join(format!("sarp-ds-{}.jsonl.gz", std::process::id()));
        let file = std::fs::File::create(&path).unwrap();
        let mut gz = flate2::write::GzEncoder::new(file, flate2::Compression::fast());
        write_jsonl(&mut gz, &recs).unwrap();
        gz.finish().unwrap();
        let ds = SceneGraphDataset::load_jsonl(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        assert_eq!(ds.image_count(), 2);
        assert_eq!(ds.triplet_count("Apple", "on", "CounterTop"), 1);
        assert!(matches!(
            SceneGraphDataset::load_jsonl(Path::new("/nonexistent/x.jsonl")),
            Err(DatasetError::Io { .. })
        ));
        let missing = b"{\"triplets\":[]}\n";
        assert!(matches!(
            read_jsonl(&missing[..]),
            Err(DatasetError::Parse { line: 1, .. })
        ));
    }
}
