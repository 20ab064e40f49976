//! Marginals of a UAI network as the `sarp bp` command prints them, kept here so the CLI module
//! only parses arguments and the same code backs the `bp_json` example and the pgmpy check.

use serde::Serialize;

use crate::bp::{bp_marginals, BpOptions};
use crate::exact::exact_marginals;
use crate::factor_graph::{Evidence, FactorGraph, InferenceError};

/// What `sarp bp --json` prints: `{"marginals": [[p0, p1, ...] per variable], "iterations",
/// "converged"}`. Exact inference reports 0 iterations and `converged: true`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MarginalsReport {
    pub marginals: Vec<Vec<f64>>,
    pub iterations: usize,
    pub converged: bool,
}

/// Runs BP (or exact inference when `exact`) under `evidence`.
pub fn marginals_report(
    graph: &FactorGraph,
    evidence: &Evidence,
    exact: bool,
    opts: &BpOptions,
) -> Result<MarginalsReport, InferenceError> {
    if exact {
        return Ok(MarginalsReport {
            marginals: exact_marginals(graph, evidence)?,
            iterations: 0,
            converged: true,
        });
    }
    let r = bp_marginals(graph, evidence, opts)?;
    Ok(MarginalsReport {
        marginals: r.marginals,
        iterations: r.iterations,
        converged: r.converged,
    })
}

impl MarginalsReport {
    /// Human-readable form: one line per variable, then the loop's outcome.
    pub fn to_text(&self) -> String {
        let mut s = String::new();
        for (i, m) in self.marginals.iter().enumerate() {
            let vals: Vec<String> = m.iter().map(|p| format!("{p:.6}")).collect();
            s.push_str(&format!("x{i}: {}\n", vals.join(" ")));
        }
        s.push_str(&format!(
            "iterations: {}\nconverged: {}\n",
            self.iterations, self.converged
        ));
        s
    }
}
