"""ROS 2 robots played by raw `eclipse-zenoh` and `rosbags` (no sarp code), as Nav2 robots with a
3-D detector look under rmw_zenoh: each robot namespace declares a node `nav` with a subscription
to `goal_pose` and publishers of `amcl_pose` (or, with `--pose tf`, `tf`: `map -> <ns>/odom ->
<ns>/base_link` on `/<ns>/tf`) and `detections` (liveliness tokens as rmw_zenoh writes them),
publishes its pose at 20 Hz with rmw_zenoh's attachment, takes each goal (CDR
decoded by rosbags, attachment by zenoh.ext), drives there in 0.2 s and, standing, publishes at
20 Hz the boxes the world file says are visible from the waypoint nearest the goal.

The world file (JSON, written by the test): {"domain": 0, "robots": [{"ns": "/r1", "start":
[x, y, z]}], "waypoints": [[x, y, z], ...], "visible": [[{"class_id": "mug", "x": .., "y": ..,
"z": ..}, ...], ...]}, positions in the map frame (ROS's, z up).

Once a goal has come for every robot it asks the ROS 2 graph (a liveliness query) and keeps the
tokens. It stops when its stdin closes and prints one JSON object: the goals as decoded, the
tokens, the RIHS01 hashes rosbags computes, what it sent.

Usage: ros2_robot.py --connect tcp/127.0.0.1:PORT --world world.json [--pose amcl_pose|tf]
"""
import argparse
import faulthandler
import json
import math
import queue
import sys
import threading
import time
from pathlib import Path

import numpy as np
import zenoh
from zenoh.ext import Int64, z_deserialize, z_serialize
from ros2_common import data_key, dds_name, open_client, typestore

POSE = "geometry_msgs/msg/PoseStamped"
AMCL = "geometry_msgs/msg/PoseWithCovarianceStamped"
DETS = "vision_msgs/msg/Detection3DArray"
TF = "tf2_msgs/msg/TFMessage"
# Where the robots' odometry frame starts in the map (x, y, yaw): what localisation publishes.
ODOM_IN_MAP = (0.5, -0.3, 0.3)
RATE_HZ = 20.0
DRIVE_S = 0.2


class Publisher:
    """A publisher as rmw_zenoh makes one: its data key, its token, an attachment per sample."""

    def __init__(self, robot, topic, typename, eid, qos):
        self.robot = robot
        ts, ns = robot.ts, robot.ns
        self.key = data_key(ts, robot.domain, f"{ns}/{topic}", typename)
        self.typename = typename
        self.gid = bytes([eid] * 16)
        self.seq = 0
        self.token = robot.session.liveliness().declare_token(
            f"{robot.node_prefix(eid)}/MP/%/%{ns}/nav/%{ns}%{topic}/{dds_name(typename)}/"
            f"{ts.hash_rihs01(typename)}/{qos}")
        self.sent = 0

    def put(self, msg):
        self.seq += 1
        att = z_serialize((Int64(self.seq), Int64(time.time_ns()), self.gid)).to_bytes()
        cdr = bytes(self.robot.ts.serialize_cdr(msg, self.typename))
        self.robot.session.put(self.key, cdr, attachment=att)
        self.sent += 1


class Robot:
    def __init__(self, session, ts, world, spec, node_id, pose_source):
        self.session, self.ts = session, ts
        self.domain = world["domain"]
        self.ns = spec["ns"].strip("/")
        self.world = world
        self.zid = str(session.zid())
        self.node_id = node_id
        self.pose = list(spec["start"])
        self.orientation = (0.0, 0.0, 0.0, 1.0)
        self.arrives = None  # (time, waypoint, position, orientation) of the drive under way
        self.standing_at = None
        self.goals = []
        self.node = session.liveliness().declare_token(
            f"@ros2_lv/{self.domain}/{self.zid}/{node_id}/{node_id}/NN/%/%{self.ns}/nav")
        self.inbox = queue.Queue()
        goal_key = data_key(ts, self.domain, f"{self.ns}/goal_pose", POSE)
        self.sub = session.declare_subscriber(goal_key, lambda s: self.inbox.put(s))
        self.sub_token = session.liveliness().declare_token(
            f"{self.node_prefix(node_id * 10 + 1)}/MS/%/%{self.ns}/nav/%{self.ns}%goal_pose/"
            f"{dds_name(POSE)}/{ts.hash_rihs01(POSE)}/1:2:1,10:,:,:,,")
        self.pose_source = pose_source
        if pose_source == "tf":
            self.poses = Publisher(self, "tf", TF, node_id * 10 + 2, "1:2:1,100:,:,:,,")
        else:
            self.poses = Publisher(self, "amcl_pose", AMCL, node_id * 10 + 2, "1:2:1,10:,:,:,,")
        self.boxes = Publisher(self, "detections", DETS, node_id * 10 + 3, "2:2:1,5:,:,:,,")

    def node_prefix(self, eid):
        return f"@ros2_lv/{self.domain}/{self.zid}/{self.node_id}/{eid}"

    def take_goals(self, now):
        while True:
            try:
                sample = self.inbox.get_nowait()
            except queue.Empty:
                return
            goal = self.ts.deserialize_cdr(sample.payload.to_bytes(), POSE)
            raw = sample.attachment.to_bytes() if sample.attachment is not None else b""
            seq, stamp, gid = z_deserialize(tuple[Int64, Int64, bytes], zenoh.ZBytes(raw))
            p, q = goal.pose.position, goal.pose.orientation
            position = [p.x, p.y, p.z]
            dists = [math.dist(position, w) for w in self.world["waypoints"]]
            nearest = min(range(len(dists)), key=dists.__getitem__)
            self.goals.append({
                "frame_id": goal.header.frame_id, "x": p.x, "y": p.y, "z": p.z,
                "qx": q.x, "qy": q.y, "qz": q.z, "qw": q.w,
                "attachment_len": len(raw), "seq": int(seq), "stamp": int(stamp),
                "gid": bytes(gid).hex(), "waypoint": nearest, "distance": dists[nearest],
            })
            self.standing_at = None
            self.arrives = (now + DRIVE_S, nearest, position, (q.x, q.y, q.z, q.w))

    def tick(self, now):
        T = self.ts.types
        sec, nsec = divmod(time.time_ns(), 1_000_000_000)
        header = T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id="map")
        if self.arrives is not None and now >= self.arrives[0]:
            _, self.standing_at, self.pose, self.orientation = self.arrives
            self.arrives = None
        point = T["geometry_msgs/msg/Point"]
        quat = T["geometry_msgs/msg/Quaternion"]
        pose = T["geometry_msgs/msg/Pose"](
            position=point(x=self.pose[0], y=self.pose[1], z=self.pose[2]),
            orientation=quat(x=self.orientation[0], y=self.orientation[1],
                             z=self.orientation[2], w=self.orientation[3]))
        if self.pose_source == "tf":
            self.poses.put(self.transforms(header))
        else:
            self.poses.put(T[AMCL](
                header=header,
                pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36))))
        if self.standing_at is None:
            return
        detections = []
        for k, b in enumerate(self.world["visible"][self.standing_at]):
            centre = T["geometry_msgs/msg/Pose"](
                position=point(x=b["x"], y=b["y"], z=b["z"]),
                orientation=quat(x=0.0, y=0.0, z=0.0, w=1.0))
            detections.append(T["vision_msgs/msg/Detection3D"](
                header=header,
                results=[T["vision_msgs/msg/ObjectHypothesisWithPose"](
                    hypothesis=T["vision_msgs/msg/ObjectHypothesis"](class_id=b["class_id"], score=0.9),
                    pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=centre, covariance=np.zeros(36)))],
                bbox=T["vision_msgs/msg/BoundingBox3D"](
                    center=centre, size=T["geometry_msgs/msg/Vector3"](x=0.2, y=0.2, z=0.2)),
                id=f"{self.standing_at}-{k}"))
        self.boxes.put(T[DETS](header=header, detections=detections))


def yaw_quaternion(T, yaw):
    return T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def transforms(self, header):
    """map -> <ns>/odom (fixed) and <ns>/odom -> <ns>/base_link (the pose seen from odom)."""
    T = self.ts.types
    ox, oy, oyaw = ODOM_IN_MAP
    x, y, z = self.pose
    qx, qy, qz, qw = self.orientation
    yaw = 2 * math.atan2(qz, qw)
    dx, dy = x - ox, y - oy
    c, s = math.cos(-oyaw), math.sin(-oyaw)
    vec = T["geometry_msgs/msg/Vector3"]

    def stamped(parent, child, tx, ty, tz, tyaw):
        h = T["std_msgs/msg/Header"](stamp=header.stamp, frame_id=parent)
        return T["geometry_msgs/msg/TransformStamped"](
            header=h, child_frame_id=child,
            transform=T["geometry_msgs/msg/Transform"](
                translation=vec(x=tx, y=ty, z=tz), rotation=yaw_quaternion(T, tyaw)))

    return T[TF](transforms=[
        stamped("map", f"{self.ns}/odom", ox, oy, 0.0, oyaw),
        stamped(f"{self.ns}/odom", f"{self.ns}/base_link", c * dx - s * dy, s * dx + c * dy, z, yaw - oyaw),
    ])


Robot.transforms = transforms


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--connect", required=True)
    ap.add_argument("--world", required=True)
    ap.add_argument("--timeout-s", type=float, default=150.0)
    ap.add_argument("--pose", choices=["amcl_pose", "tf"], default="amcl_pose",
                    help="publish the pose on amcl_pose, or as map -> odom -> base_link on <ns>/tf")
    args = ap.parse_args()
    # A peer that hangs says where, and ends, instead of holding up the test.
    faulthandler.dump_traceback_later(args.timeout_s, exit=True)
    world = json.loads(Path(args.world).read_text())
    ts = typestore()
    session = open_client(args.connect)
    robots = [Robot(session, ts, world, spec, i + 1, args.pose) for i, spec in enumerate(world["robots"])]
    stop = threading.Event()
    threading.Thread(target=lambda: (sys.stdin.read(), stop.set()), daemon=True).start()
    tokens = None
    while not stop.is_set():
        now = time.monotonic()
        for r in robots:
            r.take_goals(now)
            r.tick(now)
        if tokens is None and all(r.goals for r in robots):
            replies = session.liveliness().get(f"@ros2_lv/{world['domain']}/**", timeout=5.0)
            tokens = sorted(str(r.ok.key_expr) for r in replies if r.ok)
        time.sleep(1.0 / RATE_HZ)
    json.dump({
        "zid": str(session.zid()),
        "tokens": tokens or [],
        "hashes": {t: ts.hash_rihs01(t) for t in (POSE, AMCL, DETS, TF)},
        "robots": {r.ns: {"goals": r.goals, "poses_sent": r.poses.sent,
                          "detections_sent": r.boxes.sent} for r in robots},
    }, sys.stdout)
    sys.stdout.flush()
    session.close()


if __name__ == "__main__":
    main()
