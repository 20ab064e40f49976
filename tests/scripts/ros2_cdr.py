"""Reference CDR payloads, type hashes and schemas for sarp-ros2, from `rosbags`.

For each message type sarp-ros2 has, writes JSON lines to stdout:
  {"type": T, "hash": RIHS01 from rosbags, "msgdef": rosbag2 ros2msg schema text}
  {"type": T, "value": {...}, "cdr": hex of rosbags' CDR serialization}   (--cases of them)
Values are drawn at random (seeded) from each type's field definitions: strings with and
without non-ASCII text, empty and non-empty sequences, extreme integers, floats of every sign
and scale (float32 fields hold float32 values). `vision_msgs` is registered from the package's
own .msg files in ros2_msgs/ (rosbags does not ship it).

Usage: ros2_cdr.py --cases N --seed S
"""
import argparse
import json
import random
import sys

import numpy as np
from ros2_common import typestore
from rosbags.typesys.store import Nodetype

TYPES = [
    "builtin_interfaces/msg/Time",
    "builtin_interfaces/msg/Duration",
    "std_msgs/msg/Header",
    "std_msgs/msg/String",
    "std_msgs/msg/ColorRGBA",
    "geometry_msgs/msg/Point",
    "geometry_msgs/msg/Vector3",
    "geometry_msgs/msg/Quaternion",
    "geometry_msgs/msg/Pose",
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PoseWithCovariance",
    "geometry_msgs/msg/PoseWithCovarianceStamped",
    "geometry_msgs/msg/Transform",
    "geometry_msgs/msg/TransformStamped",
    "tf2_msgs/msg/TFMessage",
    "vision_msgs/msg/ObjectHypothesis",
    "vision_msgs/msg/ObjectHypothesisWithPose",
    "vision_msgs/msg/BoundingBox3D",
    "vision_msgs/msg/Detection3D",
    "vision_msgs/msg/Detection3DArray",
    "sensor_msgs/msg/CompressedImage",
    "visualization_msgs/msg/UVCoordinate",
    "visualization_msgs/msg/MeshFile",
    "visualization_msgs/msg/Marker",
    "visualization_msgs/msg/MarkerArray",
]

INT_RANGES = {
    "int8": (-(2**7), 2**7 - 1), "uint8": (0, 2**8 - 1),
    "int16": (-(2**15), 2**15 - 1), "uint16": (0, 2**16 - 1),
    "int32": (-(2**31), 2**31 - 1), "uint32": (0, 2**32 - 1),
    "int64": (-(2**63), 2**63 - 1), "uint64": (0, 2**64 - 1),
}
NUMPY = {"uint8": np.uint8, "int8": np.int8, "float64": np.float64, "float32": np.float32}
WORDS = ["", "map", "robot1/base_link", "Küche", "mug_0", "x" * 37, "名前"]


def scalar(rng, name):
    if name == "bool":
        return rng.random() < 0.5
    if name in INT_RANGES:
        lo, hi = INT_RANGES[name]
        return rng.choice([lo, hi, 0, 1, rng.randint(lo, hi)])
    if name == "float64":
        return rng.choice([0.0, -0.0, 1.0, -1e300, 5e-324, rng.uniform(-1e3, 1e3), rng.gauss(0, 1e9)])
    if name == "float32":
        return float(np.float32(rng.choice([0.0, 1.0, -3.5, rng.uniform(-1e3, 1e3)])))
    if name == "string":
        return rng.choice(WORDS)
    raise ValueError(f"no generator for {name}")


def value(ts, rng, typename, depth=0):
    """A random message of `typename`: (rosbags object, JSON-able dict)."""
    msgobj, js = {}, {}
    for fname, desc in ts.fielddefs[typename][1]:
        kind = desc[0]
        if kind == Nodetype.BASE:
            v = scalar(rng, desc[1][0])
            msgobj[fname], js[fname] = v, v
        elif kind == Nodetype.NAME:
            msgobj[fname], js[fname] = value(ts, rng, desc[1], depth + 1)
        elif kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            (ekind, edesc), count = desc[1]
            n = count if kind == Nodetype.ARRAY else rng.choice([0, 1, 2, 3] if depth < 2 else [0, 1])
            if ekind == Nodetype.BASE:
                items = [scalar(rng, edesc[0]) for _ in range(n)]
                msgobj[fname] = np.array(items, dtype=NUMPY[edesc[0]]) if edesc[0] in NUMPY else items
                js[fname] = items
            else:
                pairs = [value(ts, rng, edesc, depth + 1) for _ in range(n)]
                msgobj[fname] = [p[0] for p in pairs]
                js[fname] = [p[1] for p in pairs]
        else:
            raise ValueError(f"{typename}.{fname}: unsupported node type {kind}")
    return ts.types[typename](**msgobj), js


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cases", type=int, default=20)
    ap.add_argument("--seed", type=int, default=2022)
    args = ap.parse_args()
    ts = typestore()
    rng = random.Random(args.seed)
    out = sys.stdout
    for t in TYPES:
        msgdef, _ = ts.generate_msgdef(t, ros_version=2)
        out.write(json.dumps({"type": t, "hash": ts.hash_rihs01(t), "msgdef": msgdef}) + "\n")
        for _ in range(args.cases):
            obj, js = value(ts, rng, t)
            cdr = bytes(ts.serialize_cdr(obj, t))
            # rosbags must read its own bytes back: a generator bug shows here, not in Rust.
            ts.deserialize_cdr(cdr, t)
            out.write(json.dumps({"type": t, "value": js, "cdr": cdr.hex()}, ensure_ascii=False) + "\n")


if __name__ == "__main__":
    main()
