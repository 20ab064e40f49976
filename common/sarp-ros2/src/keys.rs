//! rmw_zenoh's names on the Zenoh side: the data key of a topic, the liveliness tokens of a node
//! and of its publishers and subscriptions (what `ros2 node list` and `ros2 topic list -t` read),
//! and the QoS text inside them.
//!
//! Formats as rmw_zenoh's `liveliness_utils.cpp` writes them: names in tokens are mangled
//! (`/` becomes `%`, an empty name is `%`); the data key keeps the topic's slashes.

use crate::types::TypeDescription;
use std::fmt;
use thiserror::Error;

/// The prefix of every ROS 2 liveliness token.
pub const ADMIN_SPACE: &str = "@ros2_lv";

/// A 16-byte id for the entity a liveliness token names (the GID of its samples' attachment):
/// the first 16 bytes of the token's SHA-256. rmw_zenoh hashes the token with XXH3-128; no
/// receiver checks how a GID was made, only that each entity's is its own.
pub fn gid(token: &str) -> [u8; 16] {
    use sha2::{Digest, Sha256};
    let d = Sha256::digest(token.as_bytes());
    let mut g = [0u8; 16];
    g.copy_from_slice(&d[..16]);
    g
}

/// `name` as rmw_zenoh puts it in a token: `/` -> `%`; empty -> `%`.
pub fn mangle(name: &str) -> String {
    if name.is_empty() {
        "%".into()
    } else {
        name.replace('/', "%")
    }
}

/// The inverse of [`mangle`].
pub fn demangle(name: &str) -> String {
    name.replace('%', "/")
}

/// A fully qualified topic name: `/` then the namespace's parts and the name
/// (`topic_name("/robot1", "goal_pose")` is `/robot1/goal_pose`; an absolute name stays).
pub fn topic_name(namespace: &str, name: &str) -> String {
    if name.starts_with('/') {
        return name.to_string();
    }
    let ns = namespace.trim_end_matches('/');
    if ns.is_empty() {
        format!("/{name}")
    } else if ns.starts_with('/') {
        format!("{ns}/{name}")
    } else {
        format!("/{ns}/{name}")
    }
}

/// The key a topic's samples travel on:
/// `<domain>/<topic without its leading '/'>/<pkg>::msg::dds_::<Type>_/<RIHS01 hash>`.
pub fn data_key(domain: u32, topic: &str, ty: &'static TypeDescription) -> String {
    format!(
        "{domain}/{}/{}/{}",
        topic.trim_matches('/'),
        ty.dds_name(),
        ty.rihs01()
    )
}

/// Delivery guarantee of a topic.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reliability {
    Reliable,
    BestEffort,
}

/// Whether late subscribers get the last samples.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Durability {
    /// Latched: a late subscriber gets the publisher's cached samples.
    TransientLocal,
    Volatile,
}

/// How many samples are kept.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum History {
    KeepLast(u32),
    KeepAll,
}

/// A topic's QoS, as far as tokens carry it (deadline, lifespan and liveliness stay defaults).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Qos {
    pub reliability: Reliability,
    pub durability: Durability,
    pub history: History,
}

impl Qos {
    /// Reliable, volatile, keep last 10: ROS 2's default for topics.
    pub const DEFAULT: Qos = Qos {
        reliability: Reliability::Reliable,
        durability: Durability::Volatile,
        history: History::KeepLast(10),
    };
    /// Best effort, volatile, keep last 5: ROS 2's sensor-data profile.
    pub const SENSOR_DATA: Qos = Qos {
        reliability: Reliability::BestEffort,
        durability: Durability::Volatile,
        history: History::KeepLast(5),
    };
    /// Reliable, transient local, keep last 1: a latched topic (a map, a scene).
    pub const LATCHED: Qos = Qos {
        reliability: Reliability::Reliable,
        durability: Durability::TransientLocal,
        history: History::KeepLast(1),
    };
}

impl fmt::Display for Qos {
    /// `<reliability>:<durability>:<history>,<depth>:<deadline>:<lifespan>:<liveliness>`, the
    /// first three written out (1 reliable / 2 best effort; 1 transient local / 2 volatile; 1
    /// keep last / 2 keep all) since rmw_zenoh's defaults moved between versions, the rest empty
    /// (rmw_zenoh's defaults): e.g. `1:2:1,10:,:,:,,`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let r = match self.reliability {
            Reliability::Reliable => 1,
            Reliability::BestEffort => 2,
        };
        let d = match self.durability {
            Durability::TransientLocal => 1,
            Durability::Volatile => 2,
        };
        let (h, depth) = match self.history {
            History::KeepLast(n) => (1, n.to_string()),
            History::KeepAll => (2, String::new()),
        };
        write!(f, "{r}:{d}:{h},{depth}:,:,:,,")
    }
}

/// The kind of an entity token.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EntityKind {
    Publisher,
    Subscription,
    ServiceServer,
    ServiceClient,
}

impl EntityKind {
    fn code(self) -> &'static str {
        match self {
            EntityKind::Publisher => "MP",
            EntityKind::Subscription => "MS",
            EntityKind::ServiceServer => "SS",
            EntityKind::ServiceClient => "SC",
        }
    }

    fn of_code(code: &str) -> Option<EntityKind> {
        Some(match code {
            "MP" => EntityKind::Publisher,
            "MS" => EntityKind::Subscription,
            "SS" => EntityKind::ServiceServer,
            "SC" => EntityKind::ServiceClient,
            _ => return None,
        })
    }
}

/// A ROS 2 node as its liveliness token names it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Node {
    pub domain: u32,
    /// The Zenoh session's id, as the session prints it.
    pub zid: String,
    /// The node's id within its session.
    pub node_id: u32,
    /// The security enclave; empty for none.
    pub enclave: String,
    /// `/` for the root namespace, `/robot1`.
    pub namespace: String,
    pub name: String,
}

impl Node {
    /// `@ros2_lv/<domain>/<zid>/<nid>/<nid>/NN/<enclave>/<namespace>/<node>`.
    pub fn token(&self) -> String {
        format!(
            "{ADMIN_SPACE}/{}/{}/{}/{}/NN/{}",
            self.domain,
            self.zid,
            self.node_id,
            self.node_id,
            self.names()
        )
    }

    fn names(&self) -> String {
        let ns = if self.namespace == "/" {
            ""
        } else {
            &self.namespace
        };
        format!(
            "{}/{}/{}",
            mangle(&self.enclave),
            mangle(ns),
            mangle(&self.name)
        )
    }
}

/// A publisher or subscription of a node, as its liveliness token names it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Entity {
    pub node: Node,
    /// The entity's id within its session (distinct from every node's and entity's id).
    pub entity_id: u32,
    pub kind: EntityKind,
    /// The fully qualified topic name, `/robot1/goal_pose`.
    pub topic: String,
    /// `geometry_msgs::msg::dds_::PoseStamped_`.
    pub type_name: String,
    /// `RIHS01_...`.
    pub type_hash: String,
    pub qos: String,
}

impl Entity {
    /// A publisher's or subscription's entity for a message type.
    pub fn topic(
        node: Node,
        entity_id: u32,
        kind: EntityKind,
        topic: &str,
        ty: &'static TypeDescription,
        qos: Qos,
    ) -> Entity {
        Entity {
            node,
            entity_id,
            kind,
            topic: topic.to_string(),
            type_name: ty.dds_name(),
            type_hash: ty.rihs01(),
            qos: qos.to_string(),
        }
    }

    /// `@ros2_lv/<domain>/<zid>/<nid>/<eid>/<MP|MS|SS|SC>/<enclave>/<namespace>/<node>/<topic>/<type>/<hash>/<qos>`.
    pub fn token(&self) -> String {
        format!(
            "{ADMIN_SPACE}/{}/{}/{}/{}/{}/{}/{}/{}/{}/{}",
            self.node.domain,
            self.node.zid,
            self.node.node_id,
            self.entity_id,
            self.kind.code(),
            self.node.names(),
            mangle(&self.topic),
            self.type_name,
            self.type_hash,
            self.qos
        )
    }

    /// The entity a token names, or why the token is not an entity token.
    pub fn parse(token: &str) -> Result<Entity, TokenError> {
        let bad = |what: &'static str| TokenError {
            token: token.chars().take(200).collect(),
            what,
        };
        let parts: Vec<&str> = token.split('/').collect();
        if parts.len() != 13 {
            return Err(bad("not 13 parts separated by '/'"));
        }
        if parts[0] != ADMIN_SPACE {
            return Err(bad("does not start with @ros2_lv"));
        }
        let kind = EntityKind::of_code(parts[5]).ok_or_else(|| bad("kind not MP, MS, SS or SC"))?;
        let num = |s: &str, what| s.parse::<u32>().map_err(|_| bad(what));
        let ns = demangle(parts[7]);
        Ok(Entity {
            node: Node {
                domain: num(parts[1], "domain id not a number")?,
                zid: parts[2].to_string(),
                node_id: num(parts[3], "node id not a number")?,
                enclave: if parts[6] == "%" {
                    String::new()
                } else {
                    demangle(parts[6])
                },
                namespace: if ns == "/" { "/".into() } else { ns },
                name: demangle(parts[8]),
            },
            entity_id: num(parts[4], "entity id not a number")?,
            kind,
            topic: demangle(parts[9]),
            type_name: parts[10].to_string(),
            type_hash: parts[11].to_string(),
            qos: parts[12..].join("/"),
        })
    }
}

/// A liveliness token that is not what it should be.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
#[error("liveliness token `{token}`: {what}")]
pub struct TokenError {
    pub token: String,
    pub what: &'static str,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::geometry_msgs::POSE_STAMPED;

    fn node() -> Node {
        Node {
            domain: 0,
            zid: "aac3178e146ba6f1fc6e6a4085074183".into(),
            node_id: 0,
            enclave: String::new(),
            namespace: "/robot1".into(),
            name: "sarp_bridge".into(),
        }
    }

    #[test]
    fn the_data_key_keeps_the_topics_slashes() {
        assert_eq!(
            data_key(0, "/robot1/goal_pose", &POSE_STAMPED),
            "0/robot1/goal_pose/geometry_msgs::msg::dds_::PoseStamped_/\
             RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8"
        );
    }

    #[test]
    fn topic_names_resolve_against_the_namespace() {
        assert_eq!(topic_name("/robot1", "goal_pose"), "/robot1/goal_pose");
        assert_eq!(topic_name("robot1/", "goal_pose"), "/robot1/goal_pose");
        assert_eq!(topic_name("/", "tf"), "/tf");
        assert_eq!(topic_name("/robot1", "/tf"), "/tf");
    }

    #[test]
    fn a_node_token_mangles_its_names() {
        assert_eq!(
            node().token(),
            "@ros2_lv/0/aac3178e146ba6f1fc6e6a4085074183/0/0/NN/%/%robot1/sarp_bridge"
        );
        let root = Node {
            namespace: "/".into(),
            ..node()
        };
        assert!(root.token().ends_with("/NN/%/%/sarp_bridge"));
    }

    #[test]
    fn an_entity_token_is_written_and_read_back() {
        let e = Entity::topic(
            node(),
            3,
            EntityKind::Publisher,
            "/robot1/goal_pose",
            &POSE_STAMPED,
            Qos::DEFAULT,
        );
        let t = e.token();
        assert_eq!(
            t,
            "@ros2_lv/0/aac3178e146ba6f1fc6e6a4085074183/0/3/MP/%/%robot1/sarp_bridge/\
             %robot1%goal_pose/geometry_msgs::msg::dds_::PoseStamped_/\
             RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8/1:2:1,10:,:,:,,"
        );
        assert_eq!(Entity::parse(&t), Ok(e));
    }

    #[test]
    fn qos_text_writes_reliability_durability_and_history() {
        assert_eq!(Qos::DEFAULT.to_string(), "1:2:1,10:,:,:,,");
        assert_eq!(Qos::SENSOR_DATA.to_string(), "2:2:1,5:,:,:,,");
        assert_eq!(Qos::LATCHED.to_string(), "1:1:1,1:,:,:,,");
        let all = Qos {
            history: History::KeepAll,
            ..Qos::DEFAULT
        };
        assert_eq!(all.to_string(), "1:2:2,:,:,:,,");
    }

    #[test]
    fn tokens_equal_those_rmw_zenoh_writes() {
        // The node token of `ros2 topic echo` under rmw_zenoh, as captured from a router.
        let cli = Node {
            domain: 0,
            zid: "22363ddafe5dc19901b95b42cce0393b".into(),
            node_id: 0,
            enclave: "/".into(),
            namespace: "/".into(),
            name: "_ros2cli_1106".into(),
        };
        assert_eq!(
            cli.token(),
            "@ros2_lv/0/22363ddafe5dc19901b95b42cce0393b/0/0/NN/%/%/_ros2cli_1106"
        );
        // rmw_zenoh leaves a QoS slot empty where it holds the default: read as it is.
        let t = "@ros2_lv/0/9ad20db4c929c8189ca587de2f90c2e2/1/2/MP/%/%/n1/%robot1%amcl_pose/\
                 geometry_msgs::msg::dds_::PoseWithCovarianceStamped_/RIHS01_x/::,10:,:,:,,";
        let e = Entity::parse(t).unwrap();
        assert_eq!(e.topic, "/robot1/amcl_pose");
        assert_eq!(e.node.name, "n1");
        assert_eq!(e.node.namespace, "/");
        assert_eq!(e.kind, EntityKind::Publisher);
        assert_eq!(e.qos, "::,10:,:,:,,");
        assert_eq!(e.token(), t);
    }

    #[test]
    fn malformed_tokens_are_refused_with_the_reason() {
        assert!(Entity::parse("@ros2_lv/0/z/0/0/NN/%/%/n")
            .unwrap_err()
            .what
            .contains("13 parts"));
        let good = Entity::topic(
            node(),
            3,
            EntityKind::Subscription,
            "/tf",
            &POSE_STAMPED,
            Qos::DEFAULT,
        )
        .token();
        let bad_kind = good.replace("/MS/", "/XX/");
        assert!(Entity::parse(&bad_kind).unwrap_err().what.contains("kind"));
        let bad_domain = good.replacen("/0/", "/x/", 1);
        assert!(Entity::parse(&bad_domain)
            .unwrap_err()
            .what
            .contains("domain"));
    }
}
