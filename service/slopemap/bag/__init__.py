"""rosbag2 bags without a ROS install (rosbags): reading, transforms, writing.

- :mod:`~slopemap.bag.reader`: open a bag, iterate its messages, choose the cloud and pose topics;
- :mod:`~slopemap.bag.tf`: /tf_static chains from a sensor to the vehicle, vehicle poses from /tf;
- :mod:`~slopemap.bag.writer`: a writer that adds a topic on its first message;
- :mod:`~slopemap.bag.payloads`: CDR payloads decoded, or their stamp read in place;
- :class:`BagError`: every problem with a bag as one readable line.

What is done with a bag (replay, record) lives in :mod:`slopemap.recording`.
"""

from slopemap.bag.errors import BagError
from slopemap.bag.payloads import cdr_stamp_ns, deserialize
from slopemap.bag.reader import (
    ODOMETRY,
    POINTCLOUD2,
    POSE_STAMPED,
    POSE_TYPES,
    Selection,
    messages,
    open_bag,
    read_tf_tree,
    select_topics,
)
from slopemap.bag.tf import TF_MESSAGE, TF_STATIC_TOPIC, TF_TOPIC, TfPoser, TfTree, compose_chain, strip_frame
from slopemap.bag.writer import STORAGES, BagWriter, storage_plugin, tf_message_cdr

__all__ = [
    "ODOMETRY",
    "POINTCLOUD2",
    "POSE_STAMPED",
    "POSE_TYPES",
    "STORAGES",
    "TF_MESSAGE",
    "TF_STATIC_TOPIC",
    "TF_TOPIC",
    "BagError",
    "BagWriter",
    "Selection",
    "TfPoser",
    "TfTree",
    "cdr_stamp_ns",
    "compose_chain",
    "deserialize",
    "messages",
    "open_bag",
    "read_tf_tree",
    "select_topics",
    "storage_plugin",
    "strip_frame",
    "tf_message_cdr",
]
