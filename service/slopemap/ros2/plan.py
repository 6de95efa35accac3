"""Which ROS 2 topics the service has, with which types and QoS, and their keys and tokens.

Topic names are the service's keys with a leading slash (``keys.ns`` ``robot``: key
``robot/slope_map/costmap`` is ``/robot/slope_map/costmap``), so one namespace serves the bridge path
and this one. Pure: the Zenoh session id comes in as a string.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence

from slopemap.config import ServiceConfig
from slopemap.ros2 import graph
from slopemap.ros2.graph import LATCHED, PUBLISHER, SENSOR_DATA, STREAM, SUBSCRIPTION, TF_STATIC, Endpoint
from slopemap.ros2.tf_static import TF_MESSAGE, TF_STATIC_TOPIC
from slopemap.ros2.types import (COSTMAP_FILTER_INFO, GRID_MAP, OCCUPANCY_GRID, ODOMETRY, POINTCLOUD2,
                                 POSE_STAMPED, type_hash)

#: output key name -> (ROS 2 type, QoS): what a Nav2 costmap layer and costmap filter subscribe with
OUTPUTS: Mapping[str, tuple[str, graph.Qos]] = {
    "costmap": (OCCUPANCY_GRID, LATCHED),
    "grid_map": (GRID_MAP, STREAM),
    "speed_mask": (OCCUPANCY_GRID, LATCHED),
    "speed_filter_info": (COSTMAP_FILTER_INFO, LATCHED),
}
POSE_TYPES: Mapping[str, tuple[str, ...]] = {"PoseStamped": (POSE_STAMPED,), "Odometry": (ODOMETRY,),
                                             "auto": (ODOMETRY, POSE_STAMPED)}


def _endpoint(kind: str, topic: str, type_name: str, qos: graph.Qos) -> Endpoint:
    return Endpoint(kind, topic, type_name, type_hash(type_name), qos)


@dataclasses.dataclass(frozen=True)
class Plan:
    """The service's node and its endpoints.

    Attributes:
        domain_id: the ROS domain (``ros2.domain_id``, else ``ROS_DOMAIN_ID``, else 0).
        node: the node's name, namespace and enclave.
        outputs: key name (``costmap``, ...) -> its publisher.
        clouds: cloud key -> its PointCloud2 subscription.
        poses: the pose subscriptions (one per type ``input.pose_type`` allows).
        tf_static: the ``/tf_static`` subscription, None when ``ros2.tf_static`` is off.
    """

    domain_id: int
    node: graph.NodeName
    outputs: Mapping[str, Endpoint]
    clouds: Mapping[str, Endpoint]
    poses: Sequence[Endpoint]
    tf_static: Endpoint | None

    def endpoints(self) -> list[Endpoint]:
        """Every endpoint, in the order their entity ids are given (1, 2, ...)."""
        tf = [self.tf_static] if self.tf_static is not None else []
        return [*self.outputs.values(), *self.clouds.values(), *self.poses, *tf]

    def node_token(self, zid: str) -> str:
        return graph.node_token(self.domain_id, zid, 0, self.node)

    def tokens(self, zid: str) -> dict[Endpoint, str]:
        """Each endpoint's liveliness token, entity ids 1, 2, ... on node 0."""
        return {e: e.token(self.domain_id, zid, 0, i, self.node) for i, e in enumerate(self.endpoints(), start=1)}


def plan(cfg: ServiceConfig, cloud_keys: Sequence[str], *, outputs: Sequence[str],
         environ: Mapping[str, str] | None = None) -> Plan:
    """The plan of a service with ``cloud_keys`` (concrete keys) publishing ``outputs`` (key names).

    Raises :class:`graph.Ros2NameError` for a key that is no ROS 2 topic or a bad ROS_DOMAIN_ID.
    """
    r = cfg.ros2
    keys = cfg.keys.resolved()
    domain = graph.domain_id(r.domain_id, environ)
    node = graph.NodeName(r.node_name, r.namespace)
    outs = {name: _endpoint(PUBLISHER, graph.topic_of_key(keys[name]), *OUTPUTS[name]) for name in outputs}
    clouds = {key: _endpoint(SUBSCRIPTION, graph.topic_of_key(key), POINTCLOUD2, SENSOR_DATA) for key in cloud_keys}
    pose_topic = graph.topic_of_key(keys["pose"])
    poses = [_endpoint(SUBSCRIPTION, pose_topic, t, graph.DEFAULT) for t in POSE_TYPES[cfg.input.pose_type]]
    tf = _endpoint(SUBSCRIPTION, TF_STATIC_TOPIC, TF_MESSAGE, TF_STATIC) if r.tf_static else None
    return Plan(domain, node, outs, clouds, poses, tf)
