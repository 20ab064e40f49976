//! Common CLI arguments and Zenoh config building.

use clap::{Args, ValueEnum};
use std::path::PathBuf;

/// Zenoh's session modes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Mode {
    Peer,
    Client,
    Router,
}

impl Mode {
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Peer => "peer",
            Mode::Client => "client",
            Mode::Router => "router",
        }
    }
}

/// The Zenoh arguments of every SARP binary. Precedence, lowest first: Zenoh's defaults, the
/// file named by `ZENOH_CONFIG`, `--config FILE`, then the explicit flags, then `--cfg` overrides.
#[derive(Debug, Clone, Default, Args)]
pub struct ZenohArgs {
    /// A Zenoh configuration file (JSON5), as zenohd reads it.
    #[arg(short = 'c', long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// The Zenoh session mode.
    #[arg(short = 'm', long, value_enum)]
    pub mode: Option<Mode>,
    /// Endpoints to connect to, e.g. `tcp/127.0.0.1:7447` (repeatable).
    #[arg(short = 'e', long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Endpoints to listen on, e.g. `tcp/127.0.0.1:7448` (repeatable).
    #[arg(short = 'l', long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Disable multicast scouting (use explicit endpoints only).
    #[arg(long)]
    pub no_multicast_scouting: bool,
    /// Any other Zenoh config key, as `KEY:VALUE` with a JSON5 value, e.g.
    /// `--cfg 'transport/link/tx/lease:3000'` (repeatable).
    #[arg(long = "cfg", value_name = "KEY:VALUE")]
    pub cfg: Vec<String>,
    /// The fleet: every key expression lives under `sarp/<fleet>/`.
    #[arg(long, default_value = "default", env = "SARP_FLEET")]
    pub fleet: String,
}

/// A config that cannot be built; says which argument or file is at fault.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read Zenoh config file {path}: {message}")]
    File { path: PathBuf, message: String },
    #[error("cannot read the Zenoh config named by ZENOH_CONFIG: {0}")]
    Env(String),
    #[error("--cfg {arg:?}: expected KEY:VALUE with a JSON5 value")]
    CfgSyntax { arg: String },
    #[error("{what} {value:?} is not accepted by Zenoh: {message}")]
    Rejected {
        what: String,
        value: String,
        message: String,
    },
}

fn json5_list(items: &[String]) -> String {
    let quoted: Vec<String> = items
        .iter()
        .map(|s| serde_json::Value::String(s.clone()).to_string())
        .collect();
    format!("[{}]", quoted.join(","))
}

impl ZenohArgs {
    /// Arguments for an isolated peer on loopback: no multicast scouting, listening on
    /// `listen`, connecting to `connect`. What tests and the embedded mode use.
    ///
    /// Zenoh's `scouting/delay` keeps its default: a peer with `connect` endpoints waits in
    /// `open` (up to that delay) until it is linked to the peers it connects to and to those
    /// they gossip about, and has their declarations (`open/return_conditions`), so its first
    /// puts find their subscribers. Setting the delay to 0 skips that wait and makes Zenoh warn
    /// "Scouting delay elapsed before start conditions are met". A peer that only listens,
    /// with multicast scouting off, does not wait at all.
    pub fn loopback_peer(fleet: &str, listen: Vec<String>, connect: Vec<String>) -> Self {
        Self {
            mode: Some(Mode::Peer),
            listen,
            connect,
            no_multicast_scouting: true,
            fleet: fleet.to_owned(),
            ..Default::default()
        }
    }

    /// The same with timestamping on: what a session that publishes latched ROS 2 topics
    /// needs (rmw_zenoh's sessions have it on).
    pub fn with_timestamping(&self) -> Self {
        let mut a = self.clone();
        a.cfg.push("timestamping/enabled:true".into());
        a
    }

    /// Builds the Zenoh config.
    pub fn to_config(&self) -> Result<zenoh::Config, ConfigError> {
        let mut config = match &self.config {
            Some(path) => zenoh::Config::from_file(path).map_err(|e| ConfigError::File {
                path: path.clone(),
                message: e.to_string(),
            })?,
            None if std::env::var_os("ZENOH_CONFIG").is_some() => {
                zenoh::Config::from_env().map_err(|e| ConfigError::Env(e.to_string()))?
            }
            None => zenoh::Config::default(),
        };
        let mut set = |key: &str, value: String, what: &str| {
            config
                .insert_json5(key, &value)
                .map_err(|e| ConfigError::Rejected {
                    what: what.to_owned(),
                    value,
                    message: e.to_string(),
                })
        };
        if let Some(mode) = self.mode {
            set("mode", format!("\"{}\"", mode.as_str()), "--mode")?;
        }
        if !self.connect.is_empty() {
            set("connect/endpoints", json5_list(&self.connect), "--connect")?;
        }
        if !self.listen.is_empty() {
            set("listen/endpoints", json5_list(&self.listen), "--listen")?;
        }
        if self.no_multicast_scouting {
            set(
                "scouting/multicast/enabled",
                "false".into(),
                "--no-multicast-scouting",
            )?;
        }
        for arg in &self.cfg {
            let (key, value) = arg
                .split_once(':')
                .filter(|(k, v)| !k.is_empty() && !v.is_empty())
                .ok_or_else(|| ConfigError::CfgSyntax { arg: arg.clone() })?;
            set(key, value.to_owned(), &format!("--cfg {key}"))?;
        }
        Ok(config)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_land_in_the_config() {
        let args = ZenohArgs {
            mode: Some(Mode::Client),
            connect: vec!["tcp/127.0.0.1:7447".into()],
            listen: vec!["tcp/127.0.0.1:7450".into()],
            no_multicast_scouting: true,
            cfg: vec!["transport/link/tx/lease:3000".into()],
            ..Default::default()
        };
        let c = args.to_config().unwrap();
        assert_eq!(c.get_json("mode").unwrap(), "\"client\"");
        assert!(c
            .get_json("connect/endpoints")
            .unwrap()
            .contains("tcp/127.0.0.1:7447"));
        assert!(c
            .get_json("listen/endpoints")
            .unwrap()
            .contains("tcp/127.0.0.1:7450"));
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
        assert_eq!(c.get_json("transport/link/tx/lease").unwrap(), "3000");
    }

    #[test]
    fn bad_arguments_name_themselves() {
        let bad_cfg = ZenohArgs {
            cfg: vec!["no-colon".into()],
            ..Default::default()
        };
        assert!(bad_cfg
            .to_config()
            .unwrap_err()
            .to_string()
            .contains("no-colon"));
        let bad_key = ZenohArgs {
            cfg: vec!["not/a/real/key:1".into()],
            ..Default::default()
        };
        assert!(bad_key
            .to_config()
            .unwrap_err()
            .to_string()
            .contains("--cfg not/a/real/key"));
        let missing = ZenohArgs {
            config: Some("/nonexistent/zenoh.json5".into()),
            ..Default::default()
        };
        assert!(missing
            .to_config()
            .unwrap_err()
            .to_string()
            .contains("/nonexistent/zenoh.json5"));
    }
}
