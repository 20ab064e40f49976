"""What the ROS 2 peer scripts share (raw `eclipse-zenoh` and `rosbags`, no sarp code): rosbags'
Kilted type store with vision_msgs registered from the package's own .msg files (in
`ros2_msgs/`), rmw_zenoh's data key of a topic, and a Zenoh client of the test's router.
"""
import json
from pathlib import Path

from rosbags.typesys import Stores, get_typestore, get_types_from_msg


def typestore():
    """ROS 2 Kilted's types, and vision_msgs from tests/scripts/ros2_msgs/vision_msgs."""
    ts = get_typestore(Stores.ROS2_KILTED)
    here = Path(__file__).parent / "ros2_msgs" / "vision_msgs"
    add = {}
    for f in sorted(here.glob("*.msg")):
        add.update(get_types_from_msg(f.read_text(), f"vision_msgs/msg/{f.stem}"))
    ts.register(add)
    return ts


def dds_name(typename):
    """`geometry_msgs/msg/PoseStamped` -> `geometry_msgs::msg::dds_::PoseStamped_`."""
    pkg, _, name = typename.split("/")
    return f"{pkg}::msg::dds_::{name}_"


def data_key(ts, domain, topic, typename):
    """rmw_zenoh's data key: `<domain>/<topic>/<dds type>/<RIHS01 hash>`."""
    return f"{domain}/{topic.strip('/')}/{dds_name(typename)}/{ts.hash_rihs01(typename)}"


def open_client(connect):
    """A Zenoh client session of the router at `connect`, multicast scouting off."""
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)
