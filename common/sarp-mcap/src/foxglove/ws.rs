//! The Foxglove WebSocket protocol (subprotocol `foxglove.websocket.v1`, foxglove/ws-protocol
//! `docs/spec.md`), without I/O: what a live server says (server info, the advertisement of
//! the [`TOPICS`], status messages, binary Message Data frames), what a client may ask
//! (subscribe, unsubscribe) and what a client that joins late is shown first ([`Latest`]).
//! The server itself (sockets, queues) is `fleet_monitor::foxglove_ws`.
//!
//! Channels are the converter's topics, one each, with the same JSON schemas as a converted
//! recording (`encoding: "json"`, `schemaEncoding: "jsonschema"`): channel id `i + 1` is
//! `TOPICS[i]`. The server offers no capability (no client publishing, parameters, services
//! or time), so a client's binary message is an error.

use super::schema::{DELETE_ALL, DELETE_MATCHING_ID};
use super::{FoxgloveMessage, FoxgloveTopic, TOPICS};
use serde_json::{json, Value};
use std::collections::{BTreeMap, VecDeque};

/// The WebSocket subprotocol a client must offer.
pub const SUBPROTOCOL: &str = "foxglove.websocket.v1";

/// Opcode of a server's binary Message Data frame.
pub const OP_MESSAGE_DATA: u8 = 0x01;

/// How many `/events` logs a client that joins late is shown.
pub const LATEST_EVENTS: usize = 100;

/// The channel id of a topic (its place in [`TOPICS`], from 1).
pub fn channel_id(topic: &FoxgloveTopic) -> u32 {
    TOPICS
        .iter()
        .position(|t| t.topic == topic.topic)
        .map_or(0, |i| i as u32 + 1)
}

/// The topic of a channel id.
pub fn channel_topic(channel: u32) -> Option<FoxgloveTopic> {
    (channel as usize)
        .checked_sub(1)
        .and_then(|i| TOPICS.get(i))
        .copied()
}

/// The Server Info message, sent first to every client.
pub fn server_info(name: &str, session_id: &str) -> String {
    json!({
        "op": "serverInfo",
        "name": name,
        "capabilities": [],
        "metadata": {"topics": TOPICS.len().to_string()},
        "sessionId": session_id,
    })
    .to_string()
}

/// The Advertise message of every channel, sent after the server info.
pub fn advertise() -> String {
    let channels: Vec<Value> = TOPICS
        .iter()
        .map(|t| {
            json!({
                "id": channel_id(t),
                "topic": t.topic,
                "encoding": "json",
                "schemaName": t.schema_name,
                "schema": t.schema,
                "schemaEncoding": "jsonschema",
            })
        })
        .collect();
    json!({"op": "advertise", "channels": channels}).to_string()
}

/// Level of a Status message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StatusLevel {
    Info = 0,
    Warning = 1,
    Error = 2,
}

/// A Status message.
pub fn status(level: StatusLevel, message: &str) -> String {
    json!({"op": "status", "level": level as u8, "message": message}).to_string()
}

/// A binary Message Data frame: opcode 0x01, the subscription id (u32 LE), the receive time
/// stamp in nanoseconds (u64 LE), the payload.
pub fn message_data(subscription: u32, timestamp_ns: u64, payload: &[u8]) -> Vec<u8> {
    let mut frame = Vec::with_capacity(13 + payload.len());
    frame.push(OP_MESSAGE_DATA);
    frame.extend_from_slice(&subscription.to_le_bytes());
    frame.extend_from_slice(&timestamp_ns.to_le_bytes());
    frame.extend_from_slice(payload);
    frame
}

/// What is wrong with a client's message; each becomes an error Status to that client.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ProtocolError {
    #[error("client message is not a JSON object: {0}")]
    NotJson(String),
    #[error("client message has no string field `op`")]
    NoOp,
    #[error("unsupported op {0:?} (this server supports subscribe and unsubscribe)")]
    UnknownOp(String),
    #[error("{op}: field `{field}` {problem}")]
    BadField {
        op: &'static str,
        field: &'static str,
        problem: String,
    },
    #[error("subscribe: no channel {channel} (channels are 1..={})", TOPICS.len())]
    UnknownChannel { channel: u64 },
    #[error("subscribe: subscription id {subscription} is already in use")]
    SubscriptionInUse { subscription: u32 },
    #[error("subscribe: channel {channel} is already subscribed (subscription {subscription})")]
    ChannelSubscribed { channel: u32, subscription: u32 },
    #[error("unsubscribe: no subscription {subscription}")]
    UnknownSubscription { subscription: u64 },
    #[error("binary client message (opcode {opcode:#04x}): this server has no clientPublish or services capability")]
    Binary { opcode: u8 },
}

/// What a client asked for, once applied to its [`ClientState`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClientEvent {
    Subscribed { subscription: u32, channel: u32 },
    Unsubscribed { subscription: u32, channel: u32 },
}

/// One client's subscriptions: subscription id -> channel id, at most one per channel.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ClientState {
    subscriptions: BTreeMap<u32, u32>,
}

fn field_u32(v: &Value, op: &'static str, field: &'static str) -> Result<u64, ProtocolError> {
    v.get(field)
        .and_then(Value::as_u64)
        .ok_or_else(|| ProtocolError::BadField {
            op,
            field,
            problem: "is missing or not a non-negative integer".into(),
        })
}

fn as_u32(n: u64, op: &'static str, field: &'static str) -> Result<u32, ProtocolError> {
    u32::try_from(n).map_err(|_| ProtocolError::BadField {
        op,
        field,
        problem: format!("{n} does not fit in 32 bits"),
    })
}

impl ClientState {
    /// The subscription of a channel, if the client has one.
    pub fn subscription_of(&self, channel: u32) -> Option<u32> {
        self.subscriptions
            .iter()
            .find(|(_, c)| **c == channel)
            .map(|(s, _)| *s)
    }

    /// Subscription id -> channel id.
    pub fn subscriptions(&self) -> &BTreeMap<u32, u32> {
        &self.subscriptions
    }

    /// A text message: the subscriptions it made or ended, and what was wrong with it (each
    /// item of a `subscribe` or `unsubscribe` is applied or refused on its own).
    pub fn on_text(&mut self, text: &str) -> (Vec<ClientEvent>, Vec<ProtocolError>) {
        let mut events = Vec::new();
        let mut errors = Vec::new();
        let v: Value = match serde_json::from_str(text) {
            Ok(v @ Value::Object(_)) => v,
            Ok(other) => {
                errors.push(ProtocolError::NotJson(format!("got {other}")));
                return (events, errors);
            }
            Err(e) => {
                errors.push(ProtocolError::NotJson(e.to_string()));
                return (events, errors);
            }
        };
        let Some(op) = v.get("op").and_then(Value::as_str) else {
            errors.push(ProtocolError::NoOp);
            return (events, errors);
        };
        match op {
            "subscribe" => {
                let Some(items) = v.get("subscriptions").and_then(Value::as_array) else {
                    errors.push(ProtocolError::BadField {
                        op: "subscribe",
                        field: "subscriptions",
                        problem: "is missing or not an array".into(),
                    });
                    return (events, errors);
                };
                for item in items {
                    match self.subscribe(item) {
                        Ok(e) => events.push(e),
                        Err(e) => errors.push(e),
                    }
                }
            }
            "unsubscribe" => {
                let Some(ids) = v.get("subscriptionIds").and_then(Value::as_array) else {
                    errors.push(ProtocolError::BadField {
                        op: "unsubscribe",
                        field: "subscriptionIds",
                        problem: "is missing or not an array".into(),
                    });
                    return (events, errors);
                };
                for id in ids {
                    let Some(n) = id.as_u64() else {
                        errors.push(ProtocolError::BadField {
                            op: "unsubscribe",
                            field: "subscriptionIds",
                            problem: format!("holds {id}, not a non-negative integer"),
                        });
                        continue;
                    };
                    match u32::try_from(n)
                        .ok()
                        .and_then(|s| Some((s, self.subscriptions.remove(&s)?)))
                    {
                        Some((subscription, channel)) => events.push(ClientEvent::Unsubscribed {
                            subscription,
                            channel,
                        }),
                        None => errors.push(ProtocolError::UnknownSubscription { subscription: n }),
                    }
                }
            }
            other => errors.push(ProtocolError::UnknownOp(other.to_owned())),
        }
        (events, errors)
    }

    fn subscribe(&mut self, item: &Value) -> Result<ClientEvent, ProtocolError> {
        let subscription = as_u32(field_u32(item, "subscribe", "id")?, "subscribe", "id")?;
        let channel = field_u32(item, "subscribe", "channelId")?;
        let channel = u32::try_from(channel)
            .ok()
            .filter(|c| channel_topic(*c).is_some())
            .ok_or(ProtocolError::UnknownChannel { channel })?;
        if self.subscriptions.contains_key(&subscription) {
            return Err(ProtocolError::SubscriptionInUse { subscription });
        }
        if let Some(existing) = self.subscription_of(channel) {
            return Err(ProtocolError::ChannelSubscribed {
                channel,
                subscription: existing,
            });
        }
        self.subscriptions.insert(subscription, channel);
        Ok(ClientEvent::Subscribed {
            subscription,
            channel,
        })
    }

    /// A binary message: this server accepts none.
    pub fn on_binary(&self, data: &[u8]) -> ProtocolError {
        ProtocolError::Binary {
            opcode: data.first().copied().unwrap_or(0),
        }
    }
}

/// The state so far of each topic, for a client that subscribes late: the scene entities
/// still shown (`/map`, `/graph`, `/robots`, `/belief`, by entity id), the last transform of
/// each frame (`/tf`), the last `/belief/plot` and the last [`LATEST_EVENTS`] logs.
#[derive(Debug, Default)]
pub struct Latest {
    /// topic -> entity id -> (time stamp, entity JSON).
    scenes: BTreeMap<&'static str, BTreeMap<String, (u64, Value)>>,
    /// child frame id -> the last message.
    transforms: BTreeMap<String, FoxgloveMessage>,
    plot: Option<FoxgloveMessage>,
    events: VecDeque<FoxgloveMessage>,
}

impl Latest {
    /// Takes in one message of the converter.
    pub fn on_message(&mut self, m: &FoxgloveMessage) {
        match m.topic.schema_name {
            "foxglove.SceneUpdate" => {
                let Ok(v) = serde_json::from_slice::<Value>(&m.data) else {
                    return;
                };
                let scene = self.scenes.entry(m.topic.topic).or_default();
                for d in v["deletions"].as_array().into_iter().flatten() {
                    match d["type"].as_u64() {
                        Some(t) if t == DELETE_ALL as u64 => scene.clear(),
                        Some(t) if t == DELETE_MATCHING_ID as u64 => {
                            if let Some(id) = d["id"].as_str() {
                                scene.remove(id);
                            }
                        }
                        _ => {}
                    }
                }
                for e in v["entities"].as_array().into_iter().flatten() {
                    if let Some(id) = e["id"].as_str() {
                        scene.insert(id.to_owned(), (m.log_time_ns, e.clone()));
                    }
                }
            }
            "foxglove.FrameTransform" => {
                let child = serde_json::from_slice::<Value>(&m.data)
                    .ok()
                    .and_then(|v| v["child_frame_id"].as_str().map(str::to_owned));
                if let Some(child) = child {
                    self.transforms.insert(child, m.clone());
                }
            }
            "foxglove.Log" => {
                if self.events.len() == LATEST_EVENTS {
                    self.events.pop_front();
                }
                self.events.push_back(m.clone());
            }
            _ => self.plot = Some(m.clone()),
        }
    }

    /// What a new subscriber of `topic` is sent first: (time stamp in ns, JSON payload).
    pub fn replay(&self, topic: &FoxgloveTopic) -> Vec<(u64, Vec<u8>)> {
        match topic.schema_name {
            "foxglove.SceneUpdate" => match self.scenes.get(topic.topic) {
                Some(scene) if !scene.is_empty() => {
                    let t = scene.values().map(|(t, _)| *t).max().unwrap_or(0);
                    let entities: Vec<&Value> = scene.values().map(|(_, e)| e).collect();
                    let update = json!({"deletions": [], "entities": entities});
                    vec![(t, update.to_string().into_bytes())]
                }
                _ => vec![],
            },
            "foxglove.FrameTransform" => self
                .transforms
                .values()
                .map(|m| (m.log_time_ns, m.data.clone()))
                .collect(),
            "foxglove.Log" => self
                .events
                .iter()
                .map(|m| (m.log_time_ns, m.data.clone()))
                .collect(),
            _ => self
                .plot
                .iter()
                .filter(|m| m.topic.topic == topic.topic)
                .map(|m| (m.log_time_ns, m.data.clone()))
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::foxglove::{BELIEF_PLOT, GRAPH, ROBOTS, TF};

    #[test]
    fn channels_are_the_converters_topics_with_their_json_schemas() {
        let v: Value = serde_json::from_str(&advertise()).unwrap();
        assert_eq!(v["op"], "advertise");
        let channels = v["channels"].as_array().unwrap();
        assert_eq!(channels.len(), TOPICS.len());
        for (c, t) in channels.iter().zip(TOPICS) {
            assert_eq!(channel_topic(c["id"].as_u64().unwrap() as u32), Some(t));
            assert_eq!(c["topic"], t.topic);
            assert_eq!(c["encoding"], "json");
            assert_eq!(c["schemaName"], t.schema_name);
            assert_eq!(c["schemaEncoding"], "jsonschema");
            // The schema is the JSON schema itself, as a string.
            let s: Value = serde_json::from_str(c["schema"].as_str().unwrap()).unwrap();
            assert!(s.is_object());
        }
        assert_eq!(channel_topic(0), None);
        assert_eq!(channel_topic(TOPICS.len() as u32 + 1), None);
    }

    #[test]
    fn message_data_frame_layout() {
        let f = message_data(0x0403_0201, 0x0807_0605_0403_0201, b"{}");
        assert_eq!(f[0], 0x01);
        assert_eq!(&f[1..5], &[1, 2, 3, 4]);
        assert_eq!(&f[5..13], &[1, 2, 3, 4, 5, 6, 7, 8]);
        assert_eq!(&f[13..], b"{}");
    }

    #[test]
    fn subscribe_and_unsubscribe_with_refusals() {
        let mut c = ClientState::default();
        let g = channel_id(&GRAPH);
        let (ev, err) = c.on_text(&format!(
            r#"{{"op":"subscribe","subscriptions":[{{"id":7,"channelId":{g}}},{{"id":8,"channelId":99}},{{"id":7,"channelId":1}},{{"id":9,"channelId":{g}}}]}}"#
        ));
        assert_eq!(
            ev,
            [ClientEvent::Subscribed {
                subscription: 7,
                channel: g
            }]
        );
        assert_eq!(
            err,
            [
                ProtocolError::UnknownChannel { channel: 99 },
                ProtocolError::SubscriptionInUse { subscription: 7 },
                ProtocolError::ChannelSubscribed {
                    channel: g,
                    subscription: 7
                },
            ]
        );
        assert_eq!(c.subscription_of(g), Some(7));
        let (ev, err) = c.on_text(r#"{"op":"unsubscribe","subscriptionIds":[7,5]}"#);
        assert_eq!(
            ev,
            [ClientEvent::Unsubscribed {
                subscription: 7,
                channel: g
            }]
        );
        assert_eq!(
            err,
            [ProtocolError::UnknownSubscription { subscription: 5 }]
        );
        assert!(c.subscriptions().is_empty());
    }

    #[test]
    fn malformed_and_unknown_messages_are_named() {
        let mut c = ClientState::default();
        for (text, want) in [
            ("not json", "not a JSON object"),
            ("[1,2]", "not a JSON object"),
            (r#"{"x":1}"#, "no string field `op`"),
            (
                r#"{"op":"setParameters"}"#,
                "unsupported op \"setParameters\"",
            ),
            (r#"{"op":"subscribe"}"#, "field `subscriptions`"),
            (
                r#"{"op":"subscribe","subscriptions":[{"id":-1,"channelId":1}]}"#,
                "field `id`",
            ),
            (
                r#"{"op":"subscribe","subscriptions":[{"id":4294967296,"channelId":1}]}"#,
                "does not fit in 32 bits",
            ),
            (
                r#"{"op":"unsubscribe","subscriptionIds":["a"]}"#,
                "subscriptionIds",
            ),
        ] {
            let (ev, err) = c.on_text(text);
            assert!(ev.is_empty(), "{text}");
            assert_eq!(err.len(), 1, "{text}");
            assert!(err[0].to_string().contains(want), "{text}: {}", err[0]);
        }
        assert!(c.on_binary(&[2, 0, 0]).to_string().contains("0x02"));
    }

    fn msg(topic: FoxgloveTopic, t: u64, v: Value) -> FoxgloveMessage {
        FoxgloveMessage {
            topic,
            log_time_ns: t,
            publish_time_ns: t,
            data: v.to_string().into_bytes(),
        }
    }

    #[test]
    fn a_late_subscriber_sees_the_scene_so_far() {
        let mut l = Latest::default();
        assert!(l.replay(&GRAPH).is_empty());
        let e = |id: &str, x: f64| json!({"id": id, "frame_id": "sarp_world", "cubes": [{"x": x}]});
        l.on_message(&msg(
            GRAPH,
            1,
            json!({"deletions": [], "entities": [e("instance/1", 1.0), e("instance/2", 2.0)]}),
        ));
        l.on_message(&msg(
            GRAPH,
            2,
            json!({"deletions": [{"type": 0, "id": "instance/1"}], "entities": [e("instance/2", 3.0), e("instance/3", 4.0)]}),
        ));
        let r = l.replay(&GRAPH);
        assert_eq!(r.len(), 1);
        assert_eq!(r[0].0, 2);
        let v: Value = serde_json::from_slice(&r[0].1).unwrap();
        let ids: Vec<&str> = v["entities"]
            .as_array()
            .unwrap()
            .iter()
            .map(|e| e["id"].as_str().unwrap())
            .collect();
        assert_eq!(ids, ["instance/2", "instance/3"]);
        assert_eq!(v["entities"][0]["cubes"][0]["x"], 3.0);
        l.on_message(&msg(
            ROBOTS,
            3,
            json!({"deletions": [], "entities": [e("robot/r1", 0.0)]}),
        ));
        l.on_message(&msg(
            ROBOTS,
            4,
            json!({"deletions": [{"type": 1, "id": ""}], "entities": []}),
        ));
        assert!(l.replay(&ROBOTS).is_empty());
        // Transforms: the last per child frame; the plot: the last one.
        l.on_message(&msg(TF, 5, json!({"child_frame_id": "robot/r1", "x": 1})));
        l.on_message(&msg(TF, 6, json!({"child_frame_id": "robot/r1", "x": 2})));
        l.on_message(&msg(TF, 7, json!({"child_frame_id": "robot/r2", "x": 3})));
        assert_eq!(
            l.replay(&TF).iter().map(|(t, _)| *t).collect::<Vec<_>>(),
            [6, 7]
        );
        l.on_message(&msg(BELIEF_PLOT, 8, json!({"max": 0.5})));
        l.on_message(&msg(BELIEF_PLOT, 9, json!({"max": 0.7})));
        assert_eq!(l.replay(&BELIEF_PLOT)[0].0, 9);
    }
}
