//! ROS 2 over Zenoh, without ROS: what a Zenoh program needs to meet ROS 2 nodes that run
//! rmw_zenoh (the tier-1 middleware since Kilted) on the same router, with no bridge process.
//!
//! * [`msg`]: the messages sarp reads and writes (`geometry_msgs`, `std_msgs`, `tf2_msgs`,
//!   `vision_msgs`, `visualization_msgs`, ...) as structs, each with its type description.
//! * [`types`]: type descriptions and what comes of them: the RIHS01 hash, the DDS type name,
//!   the `ros2msg` schema of a rosbag2 MCAP.
//! * [`cdr`]: the CDR payload (header, alignment, padding skipped), decoding hostile input into
//!   typed errors that name the field.
//! * [`attachment`]: the 33-byte attachment every sample needs.
//! * [`keys`]: data keys, node and entity liveliness tokens, QoS text.
//! * [`check`]: what a pose must be before it is believed.
//! * [`frame`]: sarp's world frame (y up) and ROS's `map` frame (z up), related once.
//!
//! No I/O and no Zenoh here: the bridge service connects these to the bus, and tests check them
//! against independent implementations (`rosbags`, the message packages' published hashes,
//! raw `eclipse-zenoh`).

pub mod attachment;
pub mod cdr;
pub mod check;
pub mod frame;
pub mod keys;
pub mod msg;
pub mod types;

pub use attachment::{Attachment, AttachmentError};
pub use cdr::{decode, encode, CdrError};
pub use msg::Message;
pub use types::TypeDescription;
