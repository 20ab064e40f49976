"""A ROS 2 robot's side of rmw_zenoh, played by raw `eclipse-zenoh` and `rosbags` (no sarp code):
connects to a router, lists the ROS 2 graph's liveliness tokens, declares a node `nav` in the
namespace and a subscription to `goal_pose` (tokens as rmw_zenoh writes them), takes one goal,
decodes its CDR with rosbags and its attachment with zenoh.ext, then answers on `amcl_pose`:
first three samples a receiver must refuse (no attachment; a 10-byte attachment; truncated
CDR), then the pose at the goal with a valid attachment. Prints one JSON object.

Usage: ros2_peer.py --connect tcp/127.0.0.1:PORT --ns /robot1
"""
import argparse
import faulthandler
import json
import queue
import sys
import time

import zenoh
from zenoh.ext import Int64, z_deserialize, z_serialize
from ros2_common import data_key, open_client, typestore

POSE = "geometry_msgs/msg/PoseStamped"
AMCL = "geometry_msgs/msg/PoseWithCovarianceStamped"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--connect", required=True)
    ap.add_argument("--ns", default="/robot1")
    args = ap.parse_args()
    # A peer that hangs says where, and ends, instead of holding up the test.
    faulthandler.dump_traceback_later(40, exit=True)
    ts = typestore()
    s = open_client(args.connect)
    zid = str(s.zid())
    ns = args.ns.strip("/")
    tokens = sorted(str(r.ok.key_expr) for r in s.liveliness().get("@ros2_lv/0/**", timeout=5.0) if r.ok)

    goals = queue.Queue()
    goal_key = data_key(ts, 0, f"{ns}/goal_pose", POSE)
    sub = s.declare_subscriber(goal_key, lambda sample: goals.put(sample))
    node = s.liveliness().declare_token(f"@ros2_lv/0/{zid}/0/0/NN/%/%{ns}/nav")
    hash_ = ts.hash_rihs01(POSE)
    sub_token = s.liveliness().declare_token(
        f"@ros2_lv/0/{zid}/0/1/MS/%/%{ns}/nav/%{ns}%goal_pose/"
        f"geometry_msgs::msg::dds_::PoseStamped_/{hash_}/1:2:1,10:,:,:,,")
    sample = goals.get(timeout=20)
    goal = ts.deserialize_cdr(sample.payload.to_bytes(), POSE)
    raw_attachment = sample.attachment.to_bytes() if sample.attachment is not None else b""
    seq, stamp, gid = z_deserialize(tuple[Int64, Int64, bytes], zenoh.ZBytes(raw_attachment))

    Pose = ts.types["geometry_msgs/msg/Pose"]
    amcl = ts.types[AMCL](
        header=goal.header,
        pose=ts.types["geometry_msgs/msg/PoseWithCovariance"](
            pose=Pose(position=goal.pose.position, orientation=goal.pose.orientation),
            covariance=__import__("numpy").zeros(36)),
    )
    cdr = bytes(ts.serialize_cdr(amcl, AMCL))
    amcl_key = data_key(ts, 0, f"{ns}/amcl_pose", AMCL)
    my_gid = bytes(range(16))
    good = z_serialize((Int64(1), Int64(time.time_ns()), my_gid)).to_bytes()
    s.put(amcl_key, cdr)                              # no attachment
    s.put(amcl_key, cdr, attachment=b"0123456789")    # short attachment
    s.put(amcl_key, cdr[: len(cdr) - 9], attachment=good)  # truncated CDR
    s.put(amcl_key, cdr, attachment=good)
    time.sleep(0.5)
    json.dump({
        "zid": zid,
        "tokens": tokens,
        "goal": {
            "frame_id": goal.header.frame_id,
            "sec": goal.header.stamp.sec,
            "x": goal.pose.position.x, "y": goal.pose.position.y, "z": goal.pose.position.z,
            "qw": goal.pose.orientation.w,
        },
        "attachment": {"len": len(raw_attachment), "seq": int(seq), "stamp": int(stamp), "gid": bytes(gid).hex()},
        "sent_gid": my_gid.hex(),
    }, sys.stdout)
    sys.stdout.flush()
    del sub, node, sub_token
    s.close()


if __name__ == "__main__":
    main()
