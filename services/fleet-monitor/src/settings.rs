//! The monitor's settings (`--service-config`).

/// Settings of the monitor (`--service-config`).
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MonitorSettings {
    /// How often the summary is published (ms).
    pub summary_period_ms: u64,
    /// Print to stdout: the status line when it changes (or, with `json`, every summary).
    pub print: bool,
    /// Print the JSON summary every period instead of the status line (for scripts).
    pub json: bool,
}

impl Default for MonitorSettings {
    fn default() -> Self {
        Self {
            summary_period_ms: 1000,
            print: true,
            json: false,
        }
    }
}
