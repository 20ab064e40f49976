//! Every key expression of the system, in one place.
//!
//! Everything lives under `sarp/<fleet>/`. What a robot may write lives under
//! `sarp/<fleet>/robot/<robot_id>/`, so that a router's access control can confine a robot to
//! its own prefix; what services derive from it (validated local graphs, the global graph,
//! commands) lives outside that prefix or is written only by services. ARCHITECTURE.md has the
//! same table; `keys_table()` generates it so the two cannot drift.

use crate::perception::is_valid_id;

/// A fleet's key space. Construct once per process from `--fleet`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keys {
    root: String,
}

/// A fleet, robot, task or service id that cannot be a key chunk.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{what} id {id:?} is not valid: use 1-64 characters of [A-Za-z0-9._-]")]
pub struct KeyError {
    pub what: &'static str,
    pub id: String,
}

fn check(what: &'static str, id: &str) -> Result<(), KeyError> {
    if is_valid_id(id) {
        Ok(())
    } else {
        Err(KeyError {
            what,
            id: id.to_owned(),
        })
    }
}

impl Keys {
    pub fn new(fleet: &str) -> Result<Self, KeyError> {
        check("fleet", fleet)?;
        Ok(Self {
            root: format!("sarp/{fleet}"),
        })
    }

    /// `sarp/<fleet>`
    pub fn root(&self) -> &str {
        &self.root
    }
    /// `sarp/<fleet>/**`: everything of this fleet (not liveliness, see [`Keys::alive_all`]).
    pub fn all(&self) -> String {
        format!("{}/**", self.root)
    }
    /// The prefix one robot may publish under: `sarp/<fleet>/robot/<id>`.
    pub fn robot_prefix(&self, robot: &str) -> String {
        format!("{}/robot/{robot}", self.root)
    }
    /// Raw perception from a robot (JSON from a foreign network, or bincode from the simulator).
    pub fn perception_raw(&self, robot: &str) -> String {
        format!("{}/perception/raw", self.robot_prefix(robot))
    }
    pub fn perception_raw_any(&self) -> String {
        self.perception_raw("*")
    }
    /// A robot's observation after each command.
    pub fn observation(&self, robot: &str) -> String {
        format!("{}/observation", self.robot_prefix(robot))
    }
    pub fn observation_any(&self) -> String {
        self.observation("*")
    }
    /// Commands to a robot (written by the policy service only).
    pub fn command(&self, robot: &str) -> String {
        format!("{}/command", self.robot_prefix(robot))
    }
    pub fn command_any(&self) -> String {
        self.command("*")
    }
    /// A robot's liveliness token.
    pub fn robot_alive(&self, robot: &str) -> String {
        format!("{}/alive", self.robot_prefix(robot))
    }
    /// A robot process's periodic status: inside its own prefix, where access control lets it
    /// publish (services use [`Keys::status`]).
    pub fn robot_status(&self, robot: &str) -> String {
        format!("{}/status", self.robot_prefix(robot))
    }
    /// Validated local scene graphs, published by the perception relay.
    pub fn local_graph(&self, robot: &str) -> String {
        format!("{}/graph/local/{robot}", self.root)
    }
    pub fn local_graph_any(&self) -> String {
        self.local_graph("*")
    }
    /// Versioned deltas of the global scene graph.
    pub fn graph_delta(&self) -> String {
        format!("{}/graph/delta", self.root)
    }
    /// Queryable: the whole global graph at its current version.
    pub fn graph_snapshot(&self) -> String {
        format!("{}/graph/snapshot", self.root)
    }
    /// Likelihood requests to the inference service (every task's: the task id is in the
    /// message). Keys carry no task id: Zenoh keeps routing state per distinct key, so a key
    /// per task would grow every session's memory with every task a fleet ever ran.
    pub fn likelihood_requests(&self) -> String {
        format!("{}/inference/request", self.root)
    }
    /// Likelihood replies from the inference service.
    pub fn likelihood_replies(&self) -> String {
        format!("{}/inference/reply", self.root)
    }
    /// Task lifecycle of every task: assignment, robot lost, end (the task id is in the
    /// message; see [`Keys::likelihood_requests`] for why it is not in the key).
    pub fn tasks(&self) -> String {
        format!("{}/tasks", self.root)
    }
    /// A service's periodic status.
    pub fn status(&self, service: &str, instance: &str) -> String {
        format!("{}/status/{service}/{instance}", self.root)
    }
    pub fn status_any(&self) -> String {
        format!("{}/status/**", self.root)
    }
    /// A service's liveliness token.
    pub fn service_alive(&self, service: &str, instance: &str) -> String {
        format!("{}/service/{service}/{instance}/alive", self.root)
    }
    /// Every liveliness token of the fleet (robots and services).
    pub fn alive_all(&self) -> String {
        format!("{}/**/alive", self.root)
    }
    /// The fleet monitor's summary.
    pub fn fleet_summary(&self) -> String {
        format!("{}/fleet/summary", self.root)
    }
    /// The bus self-test stream.
    pub fn selftest(&self) -> String {
        format!("{}/selftest", self.root)
    }

    /// The robot id in a key under `sarp/<fleet>/robot/<id>/...`, if any.
    pub fn robot_of<'k>(&self, key: &'k str) -> Option<&'k str> {
        let rest = key
            .strip_prefix(self.root.as_str())?
            .strip_prefix("/robot/")?;
        let id = rest.split('/').next()?;
        (!id.is_empty()).then_some(id)
    }

    /// Checks a robot, task or service id before it is put into a key.
    pub fn check_id(what: &'static str, id: &str) -> Result<(), KeyError> {
        check(what, id)
    }
}

/// The wire type carried on a key, from the key's shape alone. Used when a payload carries no
/// type tag (foreign JSON perception input has a plain `application/json` encoding).
pub fn type_of_key(key: &str) -> Option<&'static str> {
    let parts: Vec<&str> = key.split('/').collect();
    if parts.len() < 3 || parts[0] != "sarp" {
        return None;
    }
    Some(match &parts[2..] {
        ["robot", _, "perception", "raw"] => "sarp.RawPerception",
        ["robot", _, "observation"] => "sarp.Observation",
        ["robot", _, "command"] => "sarp.Command",
        ["robot", _, "status"] => "sarp.Status",
        ["graph", "local", _] => "sarp.LocalSceneGraph",
        ["graph", "delta"] => "sarp.GraphDelta",
        ["graph", "snapshot"] => "sarp.GraphSnapshot",
        ["inference", "request"] => "sarp.LikelihoodRequest",
        ["inference", "reply"] => "sarp.LikelihoodReply",
        ["tasks"] => "sarp.TaskEvent",
        ["status", _, _] => "sarp.Status",
        ["selftest"] => "sarp.Ping",
        _ => return None,
    })
}

/// One row of the key table: (key pattern, wire type, writer, readers).
pub fn keys_table() -> Vec<(&'static str, &'static str, &'static str, &'static str)> {
    vec![
        (
            "sarp/<fleet>/robot/<id>/perception/raw",
            "RawPerception (JSON or bincode)",
            "robot / perception bridge / sim-robot",
            "perception-relay",
        ),
        (
            "sarp/<fleet>/robot/<id>/observation",
            "Envelope<Observation>",
            "robot / sim-robot",
            "policy, fleet-monitor",
        ),
        (
            "sarp/<fleet>/robot/<id>/command",
            "Envelope<Command>",
            "policy",
            "robot / sim-robot, fleet-monitor",
        ),
        (
            "sarp/<fleet>/robot/<id>/alive",
            "liveliness token",
            "robot / sim-robot",
            "fleet-monitor, policy, recorder",
        ),
        (
            "sarp/<fleet>/robot/<id>/status",
            "Envelope<Status>",
            "robot / sim-robot",
            "fleet-monitor",
        ),
        (
            "sarp/<fleet>/graph/local/<id>",
            "Envelope<LocalSceneGraph>",
            "perception-relay",
            "graph-fusion",
        ),
        (
            "sarp/<fleet>/graph/delta",
            "Envelope<GraphDelta>",
            "graph-fusion",
            "inference, policy",
        ),
        (
            "sarp/<fleet>/graph/snapshot",
            "queryable -> Envelope<GraphSnapshot>",
            "graph-fusion",
            "inference (late join), tools",
        ),
        (
            "sarp/<fleet>/inference/request",
            "Envelope<LikelihoodRequest>",
            "policy",
            "inference",
        ),
        (
            "sarp/<fleet>/inference/reply",
            "Envelope<LikelihoodReply>",
            "inference",
            "policy",
        ),
        (
            "sarp/<fleet>/tasks",
            "Envelope<TaskEvent>",
            "sarp search / policy",
            "policy, sim-robot, fleet-monitor",
        ),
        (
            "sarp/<fleet>/status/<service>/<instance>",
            "Envelope<Status>",
            "every service",
            "fleet-monitor",
        ),
        (
            "sarp/<fleet>/service/<service>/<instance>/alive",
            "liveliness token",
            "every service",
            "fleet-monitor, recorder",
        ),
        (
            "sarp/<fleet>/fleet/summary",
            "JSON fleet summary",
            "fleet-monitor",
            "humans, dashboards",
        ),
        (
            "sarp/<fleet>/selftest",
            "Envelope<Ping>",
            "sarp selftest",
            "recorder",
        ),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn robot_keys_stay_under_the_robot_prefix() {
        let k = Keys::new("f1").unwrap();
        let p = k.robot_prefix("r7");
        for key in [
            k.perception_raw("r7"),
            k.observation("r7"),
            k.robot_alive("r7"),
        ] {
            assert!(key.starts_with(&format!("{p}/")), "{key}");
            assert_eq!(k.robot_of(&key), Some("r7"));
        }
        assert_eq!(k.perception_raw("r7"), "sarp/f1/robot/r7/perception/raw");
        assert_eq!(k.robot_of(&k.graph_delta()), None);
        assert!(!k.local_graph("r7").starts_with(&p));
    }

    #[test]
    fn every_key_maps_to_its_type() {
        let k = Keys::new("f").unwrap();
        assert_eq!(
            type_of_key(&k.perception_raw("r1")),
            Some("sarp.RawPerception")
        );
        assert_eq!(
            type_of_key(&k.local_graph("r1")),
            Some("sarp.LocalSceneGraph")
        );
        assert_eq!(type_of_key(&k.graph_delta()), Some("sarp.GraphDelta"));
        assert_eq!(
            type_of_key(&k.likelihood_replies()),
            Some("sarp.LikelihoodReply")
        );
        assert_eq!(type_of_key(&k.status("policy", "0")), Some("sarp.Status"));
        assert_eq!(type_of_key(&k.command("r2")), Some("sarp.Command"));
        assert_eq!(type_of_key(&k.robot_alive("r2")), None);
        assert_eq!(type_of_key("other/x"), None);
    }

    #[test]
    fn ids_with_key_syntax_are_refused() {
        for bad in ["", "a/b", "*", "**", "a$b", "x?y", "@admin", "a b"] {
            assert!(Keys::new(bad).is_err(), "{bad:?}");
        }
        assert!(Keys::new("fleet-1.a_b").is_ok());
    }
}
