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

#[cfg(test)]
mod tests {
    use super::*;

    /// The service's default settings run `ContextOptions::default()`, which the benches and
    /// the evaluation's default set-up take as "what the service runs".
    #[test]
    fn default_settings_run_the_default_context_options() {
        let context = InferenceSettings::default().context().unwrap();
        assert_eq!(context, ContextOptions::default());
    }

    #[test]
    fn a_misspelt_network_is_named() {
        let settings = InferenceSettings {
            network: "tree".into(),
            ..InferenceSettings::default()
        };
        let err = settings.context().unwrap_err();
        assert!(err.contains("tree"), "{err}");
    }
}
