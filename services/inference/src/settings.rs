//! The inference service's settings file.

use sarp_context::ContextOptions;

/// Settings of the inference service (`--service-config`).
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InferenceSettings {
    /// How long a request may wait for its graph version (ms).
    pub request_timeout_ms: u64,
    /// How long one snapshot query may take (ms).
    pub snapshot_timeout_ms: u64,
    /// The Markov network: `paper` (Algorithm 1: the local graphs' relations) or `star`.
    pub network: String,
    /// The potentials: `conditional`, `joint` or `literal` (`docs/design.md` §5).
    pub potentials: String,
}

impl InferenceSettings {
    /// The context options these settings name.
    pub fn context(&self) -> Result<ContextOptions, String> {
        Ok(ContextOptions {
            topology: self.network.parse()?,
            potentials: self.potentials.parse()?,
            ..ContextOptions::paper()
        })
    }
}

impl Default for InferenceSettings {
    fn default() -> Self {
        Self {
            request_timeout_ms: 3000,
            snapshot_timeout_ms: 2000,
            network: "paper".into(),
            potentials: "conditional".into(),
        }
    }
}
