"""Reads a rosbag2 MCAP with `rosbags` (an independent reader): every message is decoded from
the bag's own embedded ros2msg schemas, and a JSON summary goes to stdout:
  {"topics": {topic: {"type": msgtype, "count": n}}, "goals": [[topic, x, y, z], ...],
   "tf_children": [...], "events": [first JSON text, ...], "markers": {topic: total markers}}

Usage: read_ros2_bag.py BAG.mcap
"""
import json
import sys
from pathlib import Path

from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore


def main():
    path = Path(sys.argv[1])
    topics, goals, children, events, markers = {}, [], set(), [], {}
    # The default typestore holds nothing the bag needs: types come from its schemas.
    with AnyReader([path], default_typestore=get_typestore(Stores.EMPTY)) as reader:
        for conn in reader.connections:
            topics[conn.topic] = {"type": conn.msgtype, "count": 0}
        for conn, _, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            topics[conn.topic]["count"] += 1
            if conn.msgtype == "geometry_msgs/msg/PoseStamped":
                p = msg.pose.position
                goals.append([conn.topic, p.x, p.y, p.z])
            elif conn.msgtype == "tf2_msgs/msg/TFMessage":
                for t in msg.transforms:
                    assert t.header.frame_id == "map", t.header.frame_id
                    children.add(t.child_frame_id)
            elif conn.msgtype == "std_msgs/msg/String":
                events.append(json.loads(msg.data))
            elif conn.msgtype == "visualization_msgs/msg/MarkerArray":
                markers[conn.topic] = markers.get(conn.topic, 0) + len(msg.markers)
    json.dump({"topics": topics, "goals": goals, "tf_children": sorted(children),
               "events": events, "markers": markers}, sys.stdout)


if __name__ == "__main__":
    main()
