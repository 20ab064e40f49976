"""Hostile input for a running ros2-bridge, from a raw `eclipse-zenoh` peer playing robot
/r1: on amcl_pose and detections, samples without an attachment, with a short one, truncated
CDR, a Detection3D declaring 10^6 hypotheses, a NaN pose, an unnormalised pose, a pose in an
unknown frame; then one good pose. Every bad sample must be counted and refused by the bridge,
which must stay up and take the good pose (its robot token appears). Prints {"sent": N}.

Usage: ros2_hostile.py --connect tcp/127.0.0.1:PORT
"""
import argparse
import faulthandler
import json
import struct
import sys
import time

import numpy as np
from zenoh.ext import Int64, z_serialize
from ros2_common import data_key, open_client, typestore

AMCL = "geometry_msgs/msg/PoseWithCovarianceStamped"
DETS = "vision_msgs/msg/Detection3DArray"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--connect", required=True)
    args = ap.parse_args()
    faulthandler.dump_traceback_later(40, exit=True)
    ts = typestore()
    s = open_client(args.connect)
    T = ts.types
    seq = [0]

    def att():
        seq[0] += 1
        return z_serialize((Int64(seq[0]), Int64(time.time_ns()), bytes(range(16)))).to_bytes()

    def pose(x=0.0, y=0.0, w=1.0, frame="map"):
        return T[AMCL](
            header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=0), frame_id=frame),
            pose=T["geometry_msgs/msg/PoseWithCovariance"](
                pose=T["geometry_msgs/msg/Pose"](
                    position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
                    orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=w)),
                covariance=np.zeros(36)))

    amcl = data_key(ts, 0, "r1/amcl_pose", AMCL)
    dets = data_key(ts, 0, "r1/detections", DETS)
    good = bytes(ts.serialize_cdr(pose(), AMCL))
    # A Detection3DArray with one detection that declares 10^6 results and holds none.
    empty = T[DETS](header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=0), frame_id="map"),
                    detections=[T["vision_msgs/msg/Detection3D"](
                        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=0), frame_id="map"),
                        results=[],
                        bbox=T["vision_msgs/msg/BoundingBox3D"](
                            center=T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                                                               orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)),
                            size=T["geometry_msgs/msg/Vector3"](x=0.1, y=0.1, z=0.1)),
                        id="")])
    raw = bytearray(ts.serialize_cdr(empty, DETS))
    # header (4) + stamp 8 + "map" len 4 + 4 bytes -> 20, count 4 -> 24; detection header 8 + len 4 + 4 -> 40
    at = 4 + 8 + 8 + 4 + 8 + 8
    assert raw[at:at + 4] == b"\0\0\0\0", raw[at:at + 4]
    raw[at:at + 4] = struct.pack("<I", 1_000_000)
    sent = 0
    for k, payload, attachment in [
        (amcl, good, None),                               # ros2_no_attachment
        (amcl, good, b"short"),                           # ros2_bad_attachment
        (amcl, good[:-9], "att"),                         # ros2_bad_cdr
        (dets, bytes(raw), "att"),                        # ros2_bad_cdr (10^6 hypotheses declared)
        (dets, b"\x00\x01", "att"),                       # ros2_bad_cdr (shorter than the header)
        (amcl, bytes(ts.serialize_cdr(pose(x=float("nan")), AMCL)), "att"),  # rejected.ros2_bad_pose
        (amcl, bytes(ts.serialize_cdr(pose(w=2.0), AMCL)), "att"),           # rejected.ros2_bad_pose
        (amcl, bytes(ts.serialize_cdr(pose(frame="odom"), AMCL)), "att"),    # rejected.ros2_unknown_frame
    ]:
        if attachment == "att":
            s.put(k, payload, attachment=att())
        elif attachment is None:
            s.put(k, payload)
        else:
            s.put(k, payload, attachment=attachment)
        sent += 1
    time.sleep(0.3)
    s.put(amcl, good, attachment=att())  # the good pose: the bridge declares r1's token
    time.sleep(0.5)
    json.dump({"sent": sent}, sys.stdout)
    s.close()


if __name__ == "__main__":
    main()
