//! The ROS 2 messages sarp reads and writes, as plain structs in wire order, each with its type
//! description ([`crate::types`]), one module a ROS package. Field names and types are those of
//! the message packages of ROS 2 Jazzy and Kilted (`common_interfaces` 5.x, `vision_msgs` 4.x).

use crate::types::{Constant, Field, Primitive as P, TypeDescription};
use serde::{Deserialize, Serialize};

/// A ROS 2 message: serde gives its CDR layout, the description its name and hash.
pub trait Message: Serialize + serde::de::DeserializeOwned {
    /// The type's description, from which its name, hash and schema text come.
    fn description() -> &'static TypeDescription;
}

macro_rules! message {
    ($ty:ty, $desc:ident) => {
        impl Message for $ty {
            fn description() -> &'static TypeDescription {
                &$desc
            }
        }
    };
}

pub mod builtin_interfaces {
    use super::*;

    /// A time stamp: seconds and nanoseconds since the UNIX epoch (or the clock's start).
    #[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct Time {
        pub sec: i32,
        pub nanosec: u32,
    }

    impl Time {
        /// From nanoseconds since the epoch (clamped to what `int32` seconds hold).
        pub fn from_nanos(ns: i64) -> Time {
            let sec = ns.div_euclid(1_000_000_000);
            Time {
                sec: sec.clamp(i32::MIN as i64, i32::MAX as i64) as i32,
                nanosec: ns.rem_euclid(1_000_000_000) as u32,
            }
        }

        /// Nanoseconds since the epoch.
        pub fn nanos(&self) -> i64 {
            self.sec as i64 * 1_000_000_000 + self.nanosec as i64
        }
    }

    /// A span of time.
    #[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct Duration {
        pub sec: i32,
        pub nanosec: u32,
    }

    pub static TIME: TypeDescription = TypeDescription {
        name: "builtin_interfaces/msg/Time",
        fields: &[
            Field::prim("sec", P::Int32),
            Field::prim("nanosec", P::UInt32),
        ],
        constants: &[],
    };
    pub static DURATION: TypeDescription = TypeDescription {
        name: "builtin_interfaces/msg/Duration",
        fields: &[
            Field::prim("sec", P::Int32),
            Field::prim("nanosec", P::UInt32),
        ],
        constants: &[],
    };
    message!(Time, TIME);
    message!(Duration, DURATION);
}

pub mod std_msgs {
    use super::builtin_interfaces::{Time, TIME};
    use super::*;

    /// When and in which frame a stamped message holds.
    #[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct Header {
        pub stamp: Time,
        pub frame_id: std::string::String,
    }

    /// Text; sarp's task events travel as JSON in it.
    #[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct String {
        pub data: std::string::String,
    }

    /// A colour, each channel in 0..1.
    #[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct ColorRGBA {
        pub r: f32,
        pub g: f32,
        pub b: f32,
        pub a: f32,
    }

    pub static HEADER: TypeDescription = TypeDescription {
        name: "std_msgs/msg/Header",
        fields: &[
            Field::nested("stamp", &TIME),
            Field::prim("frame_id", P::String),
        ],
        constants: &[],
    };
    pub static STRING: TypeDescription = TypeDescription {
        name: "std_msgs/msg/String",
        fields: &[Field::prim("data", P::String)],
        constants: &[],
    };
    pub static COLOR_RGBA: TypeDescription = TypeDescription {
        name: "std_msgs/msg/ColorRGBA",
        fields: &[
            Field::prim("r", P::Float32),
            Field::prim("g", P::Float32),
            Field::prim("b", P::Float32),
            Field::prim("a", P::Float32),
        ],
        constants: &[],
    };
    message!(Header, HEADER);
    message!(String, STRING);
    message!(ColorRGBA, COLOR_RGBA);
}

pub mod geometry_msgs {
    use super::std_msgs::{Header, HEADER};
    use super::*;

    /// A position in metres.
    #[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct Point {
        pub x: f64,
        pub y: f64,
        pub z: f64,
    }

    /// A vector (a translation, a box's size).
    #[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct Vector3 {
        pub x: f64,
        pub y: f64,
        pub z: f64,
    }

    /// An orientation; receivers check it is a unit quaternion ([`crate::check`]).
    #[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
    pub struct Quaternion {
        pub x: f64,
        pub y: f64,
        pub z: f64,
        pub w: f64,
    }

    impl Point {
        /// A point of sarp's world frame (y up) in ROS's map frame (z up): [`crate::frame`].
        pub fn from_sarp(p: [f64; 3]) -> Self {
            let [x, y, z] = crate::frame::point_to_ros(p);
            Point { x, y, z }
        }
    }

    impl Default for Quaternion {
        /// The identity, as ROS defaults it.
        fn default() -> Self {
            Quaternion {
                x: 0.0,
                y: 0.0,
                z: 0.0,
                w: 1.0,
            }
        }
    }

    /// A position and an orientation.
    #[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct Pose {
        pub position: Point,
        pub orientation: Quaternion,
    }

    /// A pose in a frame at a time: Nav2's `goal_pose`.
    #[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct PoseStamped {
        pub header: Header,
        pub pose: Pose,
    }

    /// A pose with its 6x6 covariance (row-major, x y z and rotations about them).
    #[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
    pub struct PoseWithCovariance {
        pub pose: Pose,
        #[serde(with = "super::fixed_36")]
        pub covariance: [f64; 36],
    }

    impl Default for PoseWithCovariance {
        fn default() -> Self {
            PoseWithCovariance {
                pose: Pose::default(),
                covariance: [0.0; 36],
            }
        }
    }

    /// AMCL's estimate of a robot's pose in the map.
    #[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct PoseWithCovarianceStamped {
        pub header: Header,
        pub pose: PoseWithCovariance,
    }

    /// A rigid transform.
    #[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct Transform {
        pub translation: Vector3,
        pub rotation: Quaternion,
    }

    /// The transform from `header.frame_id` to `child_frame_id` (the child's pose in the parent).
    #[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct TransformStamped {
        pub header: Header,
        pub child_frame_id: std::string::String,
        pub transform: Transform,
    }

    pub static POINT: TypeDescription = TypeDescription {
        name: "geometry_msgs/msg/Point",
        fields: &[
            Field::prim("x", P::Float64),
            Field::prim("y", P::Float64),
            Field::prim("z", P::Float64),
        ],
        constants: &[],
    };
    pub static VECTOR3: TypeDescription = TypeDescription {
        name: "geometry_msgs/msg/Vector3",
        fields: &[
            Field::prim("x", P::Float64),
            Field::prim("y", P::Float64),
            Field::prim("z", P::Float64),
        ],
        constants: &[],
    };
    pub static QUATERNION: TypeDescription = TypeDescription {
        name: "geometry_msgs/msg/Quaternion",
        fields: &[
            Field::prim("x", P::Float64),
            Field::prim("y", P::Float64),
            Field::prim("z", P::Float64),
            Field::prim("w", P::Float64),
        ],
        constants: &[],
    };
    pub static POSE: TypeDescription = TypeDescription {
        name: "geometry_msgs/msg/Pose",
        fields: &[
            Field::nested("position", &POINT),
            Field::nested("orientation", &QUATERNION),
        ],
        constants: &[],
    };
    pub static POSE_STAMPED: TypeDescription = TypeDescription {
        name: "geometry_msgs/msg/PoseStamped",
        fields: &[
            Field::nested("header", &HEADER),
            Field::nested("pose", &POSE),
        ],
        constants: &[],
    };
    pub static POSE_WITH_COVARIANCE: TypeDescription = TypeDescription {
        name: "geometry_msgs/msg/PoseWithCovariance",
        fields: &[
            Field::nested("pose", &POSE),
            Field::prim("covariance", P::Float64).array(36),
        ],
        constants: &[],
    };
    pub static POSE_WITH_COVARIANCE_STAMPED: TypeDescription = TypeDescription {
        name: "geometry_msgs/msg/PoseWithCovarianceStamped",
        fields: &[
            Field::nested("header", &HEADER),
            Field::nested("pose", &POSE_WITH_COVARIANCE),
        ],
        constants: &[],
    };
    pub static TRANSFORM: TypeDescription = TypeDescription {
        name: "geometry_msgs/msg/Transform",
        fields: &[
            Field::nested("translation", &VECTOR3),
            Field::nested("rotation", &QUATERNION),
        ],
        constants: &[],
    };
    pub static TRANSFORM_STAMPED: TypeDescription = TypeDescription {
        name: "geometry_msgs/msg/TransformStamped",
        fields: &[
            Field::nested("header", &HEADER),
            Field::prim("child_frame_id", P::String),
            Field::nested("transform", &TRANSFORM),
        ],
        constants: &[],
    };
    message!(Point, POINT);
    message!(Vector3, VECTOR3);
    message!(Quaternion, QUATERNION);
    message!(Pose, POSE);
    message!(PoseStamped, POSE_STAMPED);
    message!(PoseWithCovariance, POSE_WITH_COVARIANCE);
    message!(PoseWithCovarianceStamped, POSE_WITH_COVARIANCE_STAMPED);
    message!(Transform, TRANSFORM);
    message!(TransformStamped, TRANSFORM_STAMPED);
}

pub mod tf2_msgs {
    use super::geometry_msgs::{TransformStamped, TRANSFORM_STAMPED};
    use super::*;

    /// What `/tf` carries: any number of transforms.
    #[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct TFMessage {
        pub transforms: Vec<TransformStamped>,
    }

    pub static TF_MESSAGE: TypeDescription = TypeDescription {
        name: "tf2_msgs/msg/TFMessage",
        fields: &[Field::nested("transforms", &TRANSFORM_STAMPED).sequence()],
        constants: &[],
    };
    message!(TFMessage, TF_MESSAGE);
}

pub mod vision_msgs {
    use super::geometry_msgs::{
        Point, Pose, PoseWithCovariance, Quaternion, Vector3, POSE, POSE_WITH_COVARIANCE, VECTOR3,
    };
    use super::std_msgs::{Header, HEADER};
    use super::*;

    /// A class and its score.
    #[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct ObjectHypothesis {
        pub class_id: String,
        pub score: f64,
    }

    /// A class hypothesis with the object's pose.
    #[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct ObjectHypothesisWithPose {
        pub hypothesis: ObjectHypothesis,
        pub pose: PoseWithCovariance,
    }

    /// An oriented box: its centre's pose and its size along the box's own axes.
    #[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct BoundingBox3D {
        pub center: Pose,
        pub size: Vector3,
    }

    /// One detected object: its class hypotheses and box.
    #[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct Detection3D {
        pub header: Header,
        pub results: Vec<ObjectHypothesisWithPose>,
        pub bbox: BoundingBox3D,
        pub id: String,
    }

    impl Detection3D {
        /// One object as a 3-D detector reports it: a cube of `size` metres a side, upright at
        /// `center`, with the single hypothesis `class_id` at `score` (its pose the box's).
        pub fn single(
            header: Header,
            class_id: &str,
            score: f64,
            center: Point,
            size: f64,
            id: String,
        ) -> Self {
            let pose = Pose {
                position: center,
                orientation: Quaternion::default(),
            };
            Detection3D {
                header,
                results: vec![ObjectHypothesisWithPose {
                    hypothesis: ObjectHypothesis {
                        class_id: class_id.into(),
                        score,
                    },
                    pose: PoseWithCovariance {
                        pose,
                        covariance: [0.0; 36],
                    },
                }],
                bbox: BoundingBox3D {
                    center: pose,
                    size: Vector3 {
                        x: size,
                        y: size,
                        z: size,
                    },
                },
                id,
            }
        }
    }

    /// A detector's output for one frame.
    #[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct Detection3DArray {
        pub header: Header,
        pub detections: Vec<Detection3D>,
    }

    pub static OBJECT_HYPOTHESIS: TypeDescription = TypeDescription {
        name: "vision_msgs/msg/ObjectHypothesis",
        fields: &[
            Field::prim("class_id", P::String),
            Field::prim("score", P::Float64),
        ],
        constants: &[],
    };
    pub static OBJECT_HYPOTHESIS_WITH_POSE: TypeDescription = TypeDescription {
        name: "vision_msgs/msg/ObjectHypothesisWithPose",
        fields: &[
            Field::nested("hypothesis", &OBJECT_HYPOTHESIS),
            Field::nested("pose", &POSE_WITH_COVARIANCE),
        ],
        constants: &[],
    };
    pub static BOUNDING_BOX_3D: TypeDescription = TypeDescription {
        name: "vision_msgs/msg/BoundingBox3D",
        fields: &[
            Field::nested("center", &POSE),
            Field::nested("size", &VECTOR3),
        ],
        constants: &[],
    };
    pub static DETECTION_3D: TypeDescription = TypeDescription {
        name: "vision_msgs/msg/Detection3D",
        fields: &[
            Field::nested("header", &HEADER),
            Field::nested("results", &OBJECT_HYPOTHESIS_WITH_POSE).sequence(),
            Field::nested("bbox", &BOUNDING_BOX_3D),
            Field::prim("id", P::String),
        ],
        constants: &[],
    };
    pub static DETECTION_3D_ARRAY: TypeDescription = TypeDescription {
        name: "vision_msgs/msg/Detection3DArray",
        fields: &[
            Field::nested("header", &HEADER),
            Field::nested("detections", &DETECTION_3D).sequence(),
        ],
        constants: &[],
    };
    message!(ObjectHypothesis, OBJECT_HYPOTHESIS);
    message!(ObjectHypothesisWithPose, OBJECT_HYPOTHESIS_WITH_POSE);
    message!(BoundingBox3D, BOUNDING_BOX_3D);
    message!(Detection3D, DETECTION_3D);
    message!(Detection3DArray, DETECTION_3D_ARRAY);
}

pub mod sensor_msgs {
    use super::std_msgs::{Header, HEADER};
    use super::*;

    /// A compressed image (a Marker's texture; sarp sends it empty).
    #[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct CompressedImage {
        pub header: Header,
        pub format: String,
        pub data: Vec<u8>,
    }

    pub static COMPRESSED_IMAGE: TypeDescription = TypeDescription {
        name: "sensor_msgs/msg/CompressedImage",
        fields: &[
            Field::nested("header", &HEADER),
            Field::prim("format", P::String),
            Field::prim("data", P::UInt8).sequence(),
        ],
        constants: &[],
    };
    message!(CompressedImage, COMPRESSED_IMAGE);
}

pub mod visualization_msgs {
    use super::builtin_interfaces::{Duration, DURATION};
    use super::geometry_msgs::{Point, Pose, Vector3, POINT, POSE, VECTOR3};
    use super::sensor_msgs::{CompressedImage, COMPRESSED_IMAGE};
    use super::std_msgs::{ColorRGBA, Header, COLOR_RGBA, HEADER};
    use super::*;

    /// A texture coordinate of a mesh marker.
    #[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct UVCoordinate {
        pub u: f32,
        pub v: f32,
    }

    /// An embedded mesh file of a mesh marker.
    #[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct MeshFile {
        pub filename: String,
        pub data: Vec<u8>,
    }

    /// One shape RViz draws.
    #[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct Marker {
        pub header: Header,
        pub ns: String,
        pub id: i32,
        /// [`Marker::CUBE`], [`Marker::SPHERE`], [`Marker::LINE_LIST`], [`Marker::TEXT_VIEW_FACING`]...
        pub r#type: i32,
        /// [`Marker::ADD`], [`Marker::DELETE`], [`Marker::DELETEALL`].
        pub action: i32,
        pub pose: Pose,
        pub scale: Vector3,
        pub color: ColorRGBA,
        /// Zero: forever.
        pub lifetime: Duration,
        pub frame_locked: bool,
        pub points: Vec<Point>,
        pub colors: Vec<ColorRGBA>,
        pub texture_resource: String,
        pub texture: CompressedImage,
        pub uv_coordinates: Vec<UVCoordinate>,
        pub text: String,
        pub mesh_resource: String,
        pub mesh_file: MeshFile,
        pub mesh_use_embedded_materials: bool,
    }

    impl Marker {
        pub const ARROW: i32 = 0;
        pub const CUBE: i32 = 1;
        pub const SPHERE: i32 = 2;
        pub const CYLINDER: i32 = 3;
        pub const LINE_STRIP: i32 = 4;
        pub const LINE_LIST: i32 = 5;
        pub const CUBE_LIST: i32 = 6;
        pub const SPHERE_LIST: i32 = 7;
        pub const POINTS: i32 = 8;
        pub const TEXT_VIEW_FACING: i32 = 9;
        pub const MESH_RESOURCE: i32 = 10;
        pub const TRIANGLE_LIST: i32 = 11;
        pub const ARROW_STRIP: i32 = 12;
        pub const ADD: i32 = 0;
        pub const MODIFY: i32 = 0;
        pub const DELETE: i32 = 2;
        pub const DELETEALL: i32 = 3;
    }

    /// Markers RViz draws together.
    #[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct MarkerArray {
        pub markers: Vec<Marker>,
    }

    pub static UV_COORDINATE: TypeDescription = TypeDescription {
        name: "visualization_msgs/msg/UVCoordinate",
        fields: &[Field::prim("u", P::Float32), Field::prim("v", P::Float32)],
        constants: &[],
    };
    pub static MESH_FILE: TypeDescription = TypeDescription {
        name: "visualization_msgs/msg/MeshFile",
        fields: &[
            Field::prim("filename", P::String),
            Field::prim("data", P::UInt8).sequence(),
        ],
        constants: &[],
    };
    const fn int32(name: &'static str, value: &'static str) -> Constant {
        Constant {
            name,
            primitive: P::Int32,
            value,
        }
    }
    pub static MARKER: TypeDescription = TypeDescription {
        name: "visualization_msgs/msg/Marker",
        fields: &[
            Field::nested("header", &HEADER),
            Field::prim("ns", P::String),
            Field::prim("id", P::Int32),
            Field::prim("type", P::Int32),
            Field::prim("action", P::Int32),
            Field::nested("pose", &POSE),
            Field::nested("scale", &VECTOR3),
            Field::nested("color", &COLOR_RGBA),
            Field::nested("lifetime", &DURATION),
            Field::prim("frame_locked", P::Bool),
            Field::nested("points", &POINT).sequence(),
            Field::nested("colors", &COLOR_RGBA).sequence(),
            Field::prim("texture_resource", P::String),
            Field::nested("texture", &COMPRESSED_IMAGE),
            Field::nested("uv_coordinates", &UV_COORDINATE).sequence(),
            Field::prim("text", P::String),
            Field::prim("mesh_resource", P::String),
            Field::nested("mesh_file", &MESH_FILE),
            Field::prim("mesh_use_embedded_materials", P::Bool),
        ],
        constants: &[
            int32("ARROW", "0"),
            int32("CUBE", "1"),
            int32("SPHERE", "2"),
            int32("CYLINDER", "3"),
            int32("LINE_STRIP", "4"),
            int32("LINE_LIST", "5"),
            int32("CUBE_LIST", "6"),
            int32("SPHERE_LIST", "7"),
            int32("POINTS", "8"),
            int32("TEXT_VIEW_FACING", "9"),
            int32("MESH_RESOURCE", "10"),
            int32("TRIANGLE_LIST", "11"),
            int32("ARROW_STRIP", "12"),
            int32("ADD", "0"),
            int32("MODIFY", "0"),
            int32("DELETE", "2"),
            int32("DELETEALL", "3"),
        ],
    };
    pub static MARKER_ARRAY: TypeDescription = TypeDescription {
        name: "visualization_msgs/msg/MarkerArray",
        fields: &[Field::nested("markers", &MARKER).sequence()],
        constants: &[],
    };
    message!(UVCoordinate, UV_COORDINATE);
    message!(MeshFile, MESH_FILE);
    message!(Marker, MARKER);
    message!(MarkerArray, MARKER_ARRAY);
}

/// Every message type of this module, by full name: what the tests check against independent
/// implementations, and what a bag writer looks schemas up in.
pub fn all() -> Vec<&'static TypeDescription> {
    vec![
        &builtin_interfaces::TIME,
        &builtin_interfaces::DURATION,
        &std_msgs::HEADER,
        &std_msgs::STRING,
        &std_msgs::COLOR_RGBA,
        &geometry_msgs::POINT,
        &geometry_msgs::VECTOR3,
        &geometry_msgs::QUATERNION,
        &geometry_msgs::POSE,
        &geometry_msgs::POSE_STAMPED,
        &geometry_msgs::POSE_WITH_COVARIANCE,
        &geometry_msgs::POSE_WITH_COVARIANCE_STAMPED,
        &geometry_msgs::TRANSFORM,
        &geometry_msgs::TRANSFORM_STAMPED,
        &tf2_msgs::TF_MESSAGE,
        &vision_msgs::OBJECT_HYPOTHESIS,
        &vision_msgs::OBJECT_HYPOTHESIS_WITH_POSE,
        &vision_msgs::BOUNDING_BOX_3D,
        &vision_msgs::DETECTION_3D,
        &vision_msgs::DETECTION_3D_ARRAY,
        &sensor_msgs::COMPRESSED_IMAGE,
        &visualization_msgs::UV_COORDINATE,
        &visualization_msgs::MESH_FILE,
        &visualization_msgs::MARKER,
        &visualization_msgs::MARKER_ARRAY,
    ]
}

/// serde for `float64[36]`: a fixed array, no count on the wire (serde's derive stops at 32).
mod fixed_36 {
    use serde::de::{Error, SeqAccess, Visitor};
    use serde::ser::SerializeTuple;
    use serde::{Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &[f64; 36], s: S) -> Result<S::Ok, S::Error> {
        let mut t = s.serialize_tuple(36)?;
        for x in v {
            t.serialize_element(x)?;
        }
        t.end()
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<[f64; 36], D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = [f64; 36];
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("36 float64")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<[f64; 36], A::Error> {
                let mut out = [0.0; 36];
                for (i, slot) in out.iter_mut().enumerate() {
                    *slot = seq
                        .next_element()?
                        .ok_or_else(|| A::Error::invalid_length(i, &self))?;
                }
                Ok(out)
            }
        }
        d.deserialize_tuple(36, V)
    }
}
