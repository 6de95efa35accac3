"""rmw_zenoh's key expressions: the data key of a topic, the liveliness token of a node, a publisher
or a subscription, and the QoS field inside a token. Pure string functions, no Zenoh session.

The format is rmw_zenoh_cpp's as its ``docs/design.md`` and ``liveliness_utils.cpp`` define it
(ROS 2 Jazzy 0.2.3 and later, Kilted 0.6, Rolling):

- data key ``<domain_id>/<fully qualified name without the leading slash>/<DDS type name>/<type hash>``,
  e.g. ``0/chatter/std_msgs::msg::dds_::String_/RIHS01_df66...``;
- node token ``@ros2_lv/<domain_id>/<zid>/<node_id>/<node_id>/NN/<enclave>/<namespace>/<node name>``;
- topic entity token ``@ros2_lv/<domain_id>/<zid>/<node_id>/<entity_id>/<MP|MS>/<enclave>/<namespace>/
  <node name>/<topic>/<DDS type name>/<type hash>/<qos>``; every name mangled (``/`` -> ``%``), so the
  default enclave and namespace ``/`` are ``%`` and topic ``/robot/costmap`` is ``%robot%costmap``;
- ``<qos>`` is ``reliability:durability:history,depth:deadline_s,deadline_ns:lifespan_s,lifespan_ns:
  liveliness,lease_s,lease_ns``, each value empty where it equals rmw_zenoh's default (reliable,
  volatile, keep last 42, infinite durations, automatic liveliness).
"""

from __future__ import annotations

import dataclasses
import os
import re
from collections.abc import Mapping

ADMIN_SPACE = "@ros2_lv"
NODE, PUBLISHER, SUBSCRIPTION, SERVICE, CLIENT = "NN", "MP", "MS", "SS", "SC"
ENTITY_KINDS = (NODE, PUBLISHER, SUBSCRIPTION, SERVICE, CLIENT)

# rmw/types.h enum values
RELIABLE, BEST_EFFORT = 1, 2
TRANSIENT_LOCAL, VOLATILE = 1, 2
KEEP_LAST, KEEP_ALL = 1, 2
AUTOMATIC = 1
#: RMW_DURATION_INFINITE as (sec, nsec)
INFINITE = (9223372036, 854775807)

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
#: the most a ROS_DOMAIN_ID may be (ROS 2's documented range on Linux)
MAX_DOMAIN_ID = 232


class Ros2NameError(ValueError):
    """A name ROS 2 would refuse, or a ROS_DOMAIN_ID that is no domain."""


@dataclasses.dataclass(frozen=True)
class Qos:
    """A ROS 2 QoS profile as rmw_zenoh reports it (after its defaults are filled in)."""

    reliability: int = RELIABLE
    durability: int = VOLATILE
    history: int = KEEP_LAST
    depth: int = 42
    deadline: tuple[int, int] = INFINITE
    lifespan: tuple[int, int] = INFINITE
    liveliness: int = AUTOMATIC
    lease: tuple[int, int] = INFINITE

    @property
    def transient_local(self) -> bool:
        return self.durability == TRANSIENT_LOCAL

    def keyexpr(self) -> str:
        """The token's QoS field (rmw_zenoh's ``qos_to_keyexpr``)."""
        d = Qos()

        def part(value: object, default: object) -> str:
            return "" if value == default else str(value)

        return (f"{part(self.reliability, d.reliability)}:{part(self.durability, d.durability)}:"
                f"{part(self.history, d.history)},{part(self.depth, d.depth)}:"
                f"{part(self.deadline[0], d.deadline[0])},{part(self.deadline[1], d.deadline[1])}:"
                f"{part(self.lifespan[0], d.lifespan[0])},{part(self.lifespan[1], d.lifespan[1])}:"
                f"{part(self.liveliness, d.liveliness)},{part(self.lease[0], d.lease[0])},"
                f"{part(self.lease[1], d.lease[1])}")


#: What a Nav2 costmap layer (StaticLayer with map_subscribe_transient_local) and a costmap filter
#: (its mask and filter info) ask for: reliable, transient local, keep last 1. A late subscriber
#: gets the newest sample from the publisher's cache.
LATCHED = Qos(durability=TRANSIENT_LOCAL, depth=1)
#: A stream of whole maps nobody needs old ones of.
STREAM = Qos(depth=1)
#: rclcpp's SensorDataQoS (best effort, keep last 5), what LiDAR drivers publish with.
SENSOR_DATA = Qos(reliability=BEST_EFFORT, depth=5)
#: rclcpp's default (reliable, volatile, keep last 10): odometry, poses.
DEFAULT = Qos(depth=10)
#: tf2_ros's StaticTransformBroadcaster and listener: reliable, transient local, keep last 1.
TF_STATIC = Qos(durability=TRANSIENT_LOCAL, depth=1)


@dataclasses.dataclass(frozen=True)
class NodeName:
    """A node: its name, namespace (``/`` or ``/a/b``) and SROS enclave (``/`` when none)."""

    name: str = "slopemap"
    namespace: str = "/"
    enclave: str = "/"

    def __post_init__(self) -> None:
        check_node_name(self.name)
        check_namespace(self.namespace)

    @property
    def fully_qualified(self) -> str:
        return f"{self.namespace.rstrip('/')}/{self.name}"


def check_node_name(name: str) -> str:
    if not _NAME.match(name):
        raise Ros2NameError(f"a ROS 2 node name is letters, digits and '_', not starting with a digit, got {name!r}")
    return name


def check_namespace(namespace: str) -> str:
    if namespace == "/":
        return namespace
    parts = namespace.split("/")
    if not namespace.startswith("/") or namespace.endswith("/") or not all(_NAME.match(p) for p in parts[1:]):
        raise Ros2NameError(f"a ROS 2 namespace is '/' or '/a/b' (letters, digits, '_'), got {namespace!r}")
    return namespace


def topic_of_key(key: str) -> str:
    """The ROS 2 topic a Zenoh key stands for: ``robot/slope_map/costmap`` -> ``/robot/slope_map/costmap``."""
    topic = "/" + key.strip("/")
    check_topic(topic)
    return topic


def check_topic(topic: str) -> str:
    parts = topic.split("/")
    if not topic.startswith("/") or len(parts) < 2 or not all(_NAME.match(p) for p in parts[1:]):
        raise Ros2NameError(f"{topic!r} is no ROS 2 topic name: '/'-separated tokens of letters, digits and '_', "
                            "none starting with a digit")
    return topic


def mangle(name: str) -> str:
    """A name as a single key chunk: every ``/`` becomes ``%``."""
    return name.replace("/", "%")


def dds_type_name(type_name: str) -> str:
    """``nav_msgs/msg/OccupancyGrid`` -> ``nav_msgs::msg::dds_::OccupancyGrid_``."""
    parts = type_name.split("/")
    if len(parts) != 3 or parts[1] not in ("msg", "srv", "action") or not all(parts):
        raise Ros2NameError(f"a ROS 2 type is 'package/msg/Name', got {type_name!r}")
    return f"{parts[0]}::{parts[1]}::dds_::{parts[2]}_"


def data_key(domain_id: int, topic: str, type_name: str, type_hash: str) -> str:
    """The Zenoh key rmw_zenoh publishes ``topic``'s samples on."""
    return f"{domain_id}/{topic.strip('/')}/{dds_type_name(type_name)}/{type_hash}"


def node_token(domain_id: int, zid: str, node_id: int, node: NodeName) -> str:
    """The liveliness token that makes a node visible (``ros2 node list``)."""
    return "/".join((ADMIN_SPACE, str(domain_id), zid, str(node_id), str(node_id), NODE, mangle(node.enclave),
                     mangle(node.namespace), mangle(node.name)))


@dataclasses.dataclass(frozen=True)
class Endpoint:
    """A publisher or subscription of a topic: what its token and data key say."""

    kind: str
    topic: str
    type_name: str
    type_hash: str
    qos: Qos

    def key(self, domain_id: int) -> str:
        return data_key(domain_id, self.topic, self.type_name, self.type_hash)

    def token(self, domain_id: int, zid: str, node_id: int, entity_id: int, node: NodeName) -> str:
        if self.kind not in (PUBLISHER, SUBSCRIPTION):
            raise ValueError(f"a topic endpoint is {PUBLISHER} or {SUBSCRIPTION}, got {self.kind!r}")
        return "/".join((ADMIN_SPACE, str(domain_id), zid, str(node_id), str(entity_id), self.kind,
                         mangle(node.enclave), mangle(node.namespace), mangle(node.name), mangle(self.topic),
                         dds_type_name(self.type_name), self.type_hash, self.qos.keyexpr()))


def domain_id(override: int | None = None, environ: Mapping[str, str] | None = None) -> int:
    """``override``, else ``ROS_DOMAIN_ID`` (an empty one is unset, as in rcl), else 0."""
    if override is not None:
        value, where = override, "ros2.domain_id"
    else:
        text = (os.environ if environ is None else environ).get("ROS_DOMAIN_ID", "").strip()
        if not text:
            return 0
        if not text.isdigit():
            raise Ros2NameError(f"ROS_DOMAIN_ID must be a number 0..{MAX_DOMAIN_ID}, got {text!r}")
        value, where = int(text), "ROS_DOMAIN_ID"
    if not 0 <= value <= MAX_DOMAIN_ID:
        raise Ros2NameError(f"{where} must be 0..{MAX_DOMAIN_ID}, got {value}")
    return value
