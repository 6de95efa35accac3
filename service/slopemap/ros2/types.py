"""The ROS 2 types the service reads and writes, and their RIHS01 hashes.

The definitions are ROS 2 Jazzy's (rosbags' typestore; Kilted and Rolling define these types the
same), plus grid_map_msgs and nav2_msgs as :mod:`slopemap.wire.cdr` defines them.
"""

from __future__ import annotations

import functools

from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from slopemap.ros2.typehash import rihs01
from slopemap.wire import cdr

POINTCLOUD2 = cdr.POINTCLOUD2
POSE_STAMPED = cdr.POSE_STAMPED
ODOMETRY = cdr.ODOMETRY
OCCUPANCY_GRID = cdr.OCCUPANCY_GRID
GRID_MAP = cdr.GRID_MAP
COSTMAP_FILTER_INFO = cdr.COSTMAP_FILTER_INFO
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
STRING = "std_msgs/msg/String"
#: every type the service has on a ROS 2 topic
USED = (OCCUPANCY_GRID, GRID_MAP, COSTMAP_FILTER_INFO, POINTCLOUD2, ODOMETRY, POSE_STAMPED, TF_MESSAGE)


@functools.cache
def fielddefs() -> dict:
    store = get_typestore(Stores.ROS2_JAZZY)
    extra = {}
    extra.update(get_types_from_msg(cdr.GRID_MAP_INFO_MSG, cdr.GRID_MAP_INFO))
    extra.update(get_types_from_msg(cdr.GRID_MAP_MSG, cdr.GRID_MAP))
    extra.update(get_types_from_msg(cdr.COSTMAP_FILTER_INFO_MSG, cdr.COSTMAP_FILTER_INFO))
    store.register(extra)
    return dict(store.fielddefs)


@functools.cache
def type_hash(type_name: str) -> str:
    """``RIHS01_...`` of a type (Jazzy's definition)."""
    return rihs01(fielddefs(), type_name)
