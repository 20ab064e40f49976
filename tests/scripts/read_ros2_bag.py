"""Reads a rosbag2 MCAP with `rosbags` (an independent reader): every message is decoded from
the bag's own embedded ros2msg schemas, and a JSON summary goes to stdout:
  {"topics": {topic: {"type": msgtype, "count": n}}, "goals": [[topic, x, y, z], ...],
   "tf_children": [...], "events": [first JSON text, ...], "markers": {topic: total markers}}

With --mixed, the file is a live recording (profile sarp) with ROS 2 channels beside the raw
ones: it is read with the `mcap` package, and each `cdr` channel's messages are decoded by
rosbags from the channel's own ros2msg schema (rosbags' AnyReader takes profile ros2 only).

Usage: read_ros2_bag.py BAG.mcap [--mixed]
"""
import json
import sys
from pathlib import Path

from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore


def bag_messages(path):
    """(topic, msgtype, message) of a rosbag2 MCAP, through rosbags' AnyReader."""
    # The default typestore holds nothing the bag needs: types come from its schemas.
    with AnyReader([path], default_typestore=get_typestore(Stores.EMPTY)) as reader:
        for conn in reader.connections:
            yield conn.topic, conn.msgtype, None
        for conn, _, raw in reader.messages():
            yield conn.topic, conn.msgtype, reader.deserialize(raw, conn.msgtype)


def mixed_messages(path):
    """(topic, msgtype, message) of the cdr channels of any MCAP, decoded by rosbags from each
    channel's embedded ros2msg schema."""
    from mcap.reader import make_reader
    from rosbags.typesys import get_types_from_msg

    ts = get_typestore(Stores.EMPTY)
    seen, channels = set(), set()
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if channel.message_encoding != "cdr":
                continue
            assert schema.encoding == "ros2msg", schema.encoding
            if schema.name not in seen:
                seen.add(schema.name)
                parts = schema.data.decode().split("=" * 80 + "\n")
                types = get_types_from_msg(parts[0], schema.name)
                for dep in parts[1:]:
                    head, _, text = dep.partition("\n")
                    name = head.removeprefix("MSG: ").strip()
                    pkg, typ = name.split("/")
                    types.update(get_types_from_msg(text, f"{pkg}/msg/{typ}"))
                ts.register({k: v for k, v in types.items() if k not in ts.fielddefs})
            if channel.topic not in channels:
                channels.add(channel.topic)
                yield channel.topic, schema.name, None
            yield channel.topic, schema.name, ts.deserialize_cdr(message.data, schema.name)


def main():
    path = Path(sys.argv[1])
    source = mixed_messages(path) if "--mixed" in sys.argv[2:] else bag_messages(path)
    topics, goals, children, events, markers = {}, [], set(), [], {}
    for topic, msgtype, msg in source:
        if msg is None:
            topics.setdefault(topic, {"type": msgtype, "count": 0})
            continue
        topics[topic]["count"] += 1
        if msgtype == "geometry_msgs/msg/PoseStamped":
            p = msg.pose.position
            goals.append([topic, p.x, p.y, p.z])
        elif msgtype == "tf2_msgs/msg/TFMessage":
            for t in msg.transforms:
                assert t.header.frame_id == "map", t.header.frame_id
                children.add(t.child_frame_id)
        elif msgtype == "std_msgs/msg/String":
            events.append(json.loads(msg.data))
        elif msgtype == "visualization_msgs/msg/MarkerArray":
            markers[topic] = markers.get(topic, 0) + len(msg.markers)
    json.dump({"topics": topics, "goals": goals, "tf_children": sorted(children),
               "events": events, "markers": markers}, sys.stdout)


if __name__ == "__main__":
    main()
