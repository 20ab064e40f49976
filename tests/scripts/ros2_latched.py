"""A late transient-local subscriber, as rmw_zenoh makes one (a `zenoh.ext` AdvancedSubscriber
with history and late-publisher detection), played by raw `eclipse-zenoh` and `rosbags`: it
joins after a latched topic has been published, and prints what it received (decoded
`std_msgs/String` data and attachment sequence numbers) and the topic's publisher token.

Usage: ros2_latched.py --connect tcp/127.0.0.1:PORT --topic /sarp/test [--wait-s 10]
"""
import argparse
import faulthandler
import json
import sys
import time

import zenoh
import zenoh.ext
from zenoh.ext import Int64, z_deserialize
from ros2_common import data_key, open_client, typestore

STRING = "std_msgs/msg/String"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--connect", required=True)
    ap.add_argument("--topic", required=True)
    ap.add_argument("--wait-s", type=float, default=10.0, help="how long to wait for a first sample")
    args = ap.parse_args()
    faulthandler.dump_traceback_later(30, exit=True)
    ts = typestore()
    s = open_client(args.connect)
    key = data_key(ts, 0, args.topic, STRING)
    got = []

    def on(sample):
        text = ts.deserialize_cdr(sample.payload.to_bytes(), STRING).data
        seq, _, _ = z_deserialize(tuple[Int64, Int64, bytes], sample.attachment)
        got.append({"data": text, "seq": int(seq)})

    sub = zenoh.ext.declare_advanced_subscriber(
        s, key, on, history=zenoh.ext.HistoryConfig(detect_late_publishers=True))
    deadline = time.time() + args.wait_s
    while not got and time.time() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)  # anything more that would come
    mangled = args.topic.replace("/", "%")
    tokens = sorted(str(r.ok.key_expr) for r in s.liveliness().get("@ros2_lv/0/**", timeout=5.0)
                    if r.ok and f"/MP/" in str(r.ok.key_expr) and f"/{mangled}/" in str(r.ok.key_expr))
    json.dump({"received": got, "tokens": tokens}, sys.stdout)
    sys.stdout.flush()
    sub.undeclare()
    s.close()


if __name__ == "__main__":
    main()
