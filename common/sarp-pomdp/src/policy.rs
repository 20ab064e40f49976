//! Alpha-vector policies: evaluation (`argmax_alpha alpha . b`), our JSON format, and SARSOP's
//! `.policy` XML (as written by APPL's `AlphaPlanePoolSet::writeToFile`).

use crate::sparse::SparseVec;
use serde::{Deserialize, Serialize};
use std::io::Write;

/// Version of the JSON policy format written by [`AlphaPolicy::to_json`].
pub const POLICY_FORMAT_VERSION: u32 = 1;
const FORMAT_TAG: &str = "sarp-alpha-policy";

/// Errors of policy evaluation and I/O.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    /// The belief does not fit the policy.
    #[error("belief has dimension {got}, policy has {expected} states")]
    Dimension { got: usize, expected: usize },
    /// The policy has no vectors.
    #[error("the policy has no alpha vectors")]
    Empty,
    /// A file is malformed.
    #[error("policy file: {0}")]
    Format(String),
    /// JSON syntax.
    #[error("policy JSON: {0}")]
    Json(#[from] serde_json::Error),
}

/// One alpha vector and the action it recommends.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AlphaVector {
    pub action: usize,
    pub values: Vec<f64>,
}

/// A value-function policy: a set of alpha vectors over the states.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AlphaPolicy {
    format: String,
    version: u32,
    num_states: usize,
    action_names: Vec<String>,
    vectors: Vec<AlphaVector>,
}

impl AlphaPolicy {
    /// A policy over `num_states` states; every vector must have that length and a valid action.
    pub fn new(
        num_states: usize,
        action_names: Vec<String>,
        vectors: Vec<AlphaVector>,
    ) -> Result<Self, PolicyError> {
        if vectors.is_empty() {
            return Err(PolicyError::Empty);
        }
        for (i, v) in vectors.iter().enumerate() {
            if v.values.len() != num_states {
                return Err(PolicyError::Format(format!(
                    "vector {i} has {} values, expected {num_states}",
                    v.values.len()
                )));
            }
            if v.action >= action_names.len() {
                return Err(PolicyError::Format(format!(
                    "vector {i} has action {} out of range",
                    v.action
                )));
            }
            if v.values.iter().any(|x| !x.is_finite()) {
                return Err(PolicyError::Format(format!(
                    "vector {i} has a non-finite value"
                )));
            }
        }
        Ok(AlphaPolicy {
            format: FORMAT_TAG.into(),
            version: POLICY_FORMAT_VERSION,
            num_states,
            action_names,
            vectors,
        })
    }

    /// Number of states.
    pub fn num_states(&self) -> usize {
        self.num_states
    }
    /// Action names.
    pub fn action_names(&self) -> &[String] {
        &self.action_names
    }
    /// The vectors.
    pub fn vectors(&self) -> &[AlphaVector] {
        &self.vectors
    }

    /// The best vector at `b` and its value (ties: the first).
    pub fn best(&self, b: &SparseVec) -> Result<(usize, f64), PolicyError> {
        if b.dim != self.num_states {
            return Err(PolicyError::Dimension {
                got: b.dim,
                expected: self.num_states,
            });
        }
        let mut best = (0, f64::NEG_INFINITY);
        for (i, v) in self.vectors.iter().enumerate() {
            let x = b.dot(&v.values);
            if x > best.1 {
                best = (i, x);
            }
        }
        Ok(best)
    }
    /// `argmax_alpha alpha . b`'s action.
    pub fn action(&self, b: &SparseVec) -> Result<usize, PolicyError> {
        Ok(self.vectors[self.best(b)?.0].action)
    }
    /// `max_alpha alpha . b`: the value (a lower bound when the policy comes from the solver).
    pub fn value(&self, b: &SparseVec) -> Result<f64, PolicyError> {
        Ok(self.best(b)?.1)
    }

    /// Our own format: JSON with a format tag and version.
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("a policy always serialises")
    }
    /// Reads [`Self::to_json`]'s output, checking tag, version and dimensions.
    pub fn from_json(text: &str) -> Result<Self, PolicyError> {
        let p: AlphaPolicy = serde_json::from_str(text)?;
        if p.format != FORMAT_TAG {
            return Err(PolicyError::Format(format!(
                "format tag '{}' is not '{FORMAT_TAG}'",
                p.format
            )));
        }
        if p.version != POLICY_FORMAT_VERSION {
            return Err(PolicyError::Format(format!(
                "unsupported version {}",
                p.version
            )));
        }
        AlphaPolicy::new(p.num_states, p.action_names, p.vectors)
    }

    /// SARSOP's `.policy` XML (actions as 0-based indices, one observed-variable value).
    pub fn write_sarsop_xml<W: Write>(&self, model_name: &str, out: W) -> std::io::Result<()> {
        let mut w = std::io::BufWriter::new(out);
        let model: String = model_name
            .chars()
            .map(|c| match c {
                '"' | '<' | '>' | '&' => '_',
                c => c,
            })
            .collect();
        writeln!(w, "<?xml version=\"1.0\" encoding=\"ISO-8859-1\"?>")?;
        writeln!(w, "<Policy version=\"0.1\" type=\"value\" model=\"{model}\" xmlns:xsi=\"http://www.w3.org/2001/XMLSchema-instance\" xsi:noNamespaceSchemaLocation=\"policyx.xsd\">")?;
        writeln!(
            w,
            "<AlphaVector vectorLength=\"{}\" numObsValue=\"1\" numVectors=\"{}\">",
            self.num_states,
            self.vectors.len()
        )?;
        for v in &self.vectors {
            write!(w, "<Vector action=\"{}\" obsValue=\"0\">", v.action)?;
            for x in &v.values {
                write!(w, "{x} ")?;
            }
            writeln!(w, "</Vector>")?;
        }
        writeln!(w, "</AlphaVector> </Policy>")?;
        w.flush()
    }

    /// Reads a SARSOP `.policy` file (single observed-variable value, as for `.pomdp` models).
    pub fn from_sarsop_xml(text: &str, action_names: Vec<String>) -> Result<Self, PolicyError> {
        let fmt = |m: String| PolicyError::Format(m);
        let head = text
            .find("<AlphaVector")
            .ok_or_else(|| fmt("no <AlphaVector> element".into()))?;
        let head_end = text[head..]
            .find('>')
            .ok_or_else(|| fmt("unterminated <AlphaVector>".into()))?
            + head;
        let len: usize = attr(&text[head..head_end], "vectorLength")
            .and_then(|v| v.parse().ok())
            .ok_or_else(|| fmt("missing or bad vectorLength".into()))?;
        let mut vectors = Vec::new();
        let mut rest = &text[head_end..];
        while let Some(p) = rest.find("<Vector") {
            let tag_end = rest[p..]
                .find('>')
                .ok_or_else(|| fmt("unterminated <Vector>".into()))?
                + p;
            let action: usize = attr(&rest[p..tag_end], "action")
                .and_then(|v| v.parse().ok())
                .ok_or_else(|| fmt(format!("vector {}: missing or bad action", vectors.len())))?;
            let close = rest[tag_end..]
                .find("</Vector>")
                .ok_or_else(|| fmt("missing </Vector>".into()))?
                + tag_end;
            let mut values = Vec::with_capacity(len);
            for tok in rest[tag_end + 1..close].split_ascii_whitespace() {
                values.push(
                    tok.parse::<f64>().map_err(|_| {
                        fmt(format!("vector {}: bad number '{tok}'", vectors.len()))
                    })?,
                );
            }
            vectors.push(AlphaVector { action, values });
            rest = &rest[close..];
        }
        AlphaPolicy::new(len, action_names, vectors)
    }
}

fn attr<'a>(tag: &'a str, name: &str) -> Option<&'a str> {
    let key = format!("{name}=\"");
    let p = tag.find(&key)? + key.len();
    let e = tag[p..].find('"')? + p;
    Some(&tag[p..e])
}
