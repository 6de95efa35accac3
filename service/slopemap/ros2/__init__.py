"""ROS 2 without a bridge: rmw_zenoh's dialect, as pure functions (no Zenoh session here).

- :mod:`~slopemap.ros2.graph`: data keys, liveliness tokens, QoS fields, names, ``ROS_DOMAIN_ID``;
- :mod:`~slopemap.ros2.attachment`: the per-sample attachment and an entity's GID;
- :mod:`~slopemap.ros2.typehash`: RIHS01 type hashes; :mod:`~slopemap.ros2.types` those of the types used;
- :mod:`~slopemap.ros2.plan`: the service's node, topics, QoS, keys and tokens for a configuration;
- :mod:`~slopemap.ros2.tf_static`: sensor extrinsics from ``/tf_static``.

The service's Zenoh side of it is :mod:`slopemap.service.ros2_node`.
"""

from slopemap.ros2 import attachment, graph, typehash, types
from slopemap.ros2.graph import Endpoint, NodeName, Qos, Ros2NameError, data_key, dds_type_name, node_token
from slopemap.ros2.plan import Plan, plan
from slopemap.ros2.tf_static import StaticTree
from slopemap.ros2.types import type_hash

__all__ = ["Endpoint", "NodeName", "Plan", "Qos", "Ros2NameError", "StaticTree", "attachment", "data_key",
           "dds_type_name", "graph", "node_token", "plan", "type_hash", "typehash", "types"]
