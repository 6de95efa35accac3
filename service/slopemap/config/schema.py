"""The service's configuration: one frozen pydantic model tree, validated like every message.

Each section is a :class:`Section`: ``extra="forbid"``, so an unknown key is an error, and strict for
numbers, so ``"0.3"`` is not a float (an int is). A field validator raises ``ValueError`` with a
sentence about its field; a model validator, which judges several fields, raises
:class:`~slopemap.core.fields.ParamError` naming the one at fault (dotted from the model, or in full
from the root). :func:`slopemap.config.loading.validate` turns either into a
:class:`~slopemap.config.errors.ConfigError` naming the full dotted key.

Every field has a one-line ``description``, which ``slopemap config`` prints above the key; an
optional field says what unset means in its ``json_schema_extra`` under :data:`UNSET`, and a table
of the user's naming (a frame of ``input.extrinsics``) is described under :data:`ENTRY` of the
field that holds the tables.

The method's parameters (``core``) are :class:`slopemap.core.params.CoreParams`, embedded as is (its
fields carry the same metadata as dataclass field metadata, :mod:`slopemap.core.fields`). The view's
``[view]`` table is not here: it is ``slopemap view``'s (:mod:`slopemap.config.view`).
"""

from __future__ import annotations

import dataclasses
import math
import re
import types
import typing
from collections.abc import Mapping
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from slopemap.core import layers
from slopemap.core.fields import UNSET, ParamError
from slopemap.core.params import CoreParams
from slopemap.core.pose import UNIT_QUATERNION_TOLERANCE
from slopemap.segment import SegmentationParams

#: ``json_schema_extra`` key of a dict-of-tables field: the description of each table in it.
ENTRY = "entry"

_KEY_CHUNK = re.compile(r"^[^/*$#?\s]+$")
#: the configurable keys of section ``keys``, besides ``ns``
KEY_NAMES = ("cloud", "pose", "tile_prefix", "latest", "costmap", "grid_map", "speed_mask", "speed_filter_info",
             "status", "alive")


def _split_list(value: Any) -> Any:
    """Let a list be given as ``"a,b"`` (environment variables, ``--set``)."""
    if isinstance(value, str):
        return [part.strip() for part in value.split(",") if part.strip()]
    return value


def _key_expr_problem(value: str) -> str | None:
    """What is wrong with ``value`` as a Zenoh key, or None."""
    if not value or any(not _KEY_CHUNK.match(chunk) for chunk in value.split("/")):
        return (f"must be a key of '/'-separated non-empty chunks without wildcards, '$', '#', '?' or spaces, "
                f"got {value!r}")
    return None


def _stray(ann: Any, value: Any) -> tuple[Any, str] | None:
    """The first string or bool in ``value`` where ``ann`` declares a number (a tuple's items too) and
    the number it should be, e.g. ``("0.3", "a number")``; None if there is none. An int is a float;
    every other mismatch is pydantic's to find."""
    if ann is float or ann is int:
        return (value, "a number" if ann is float else "an integer") if isinstance(value, (str, bool)) else None
    origin, args = typing.get_origin(ann), typing.get_args(ann)
    if origin in (typing.Union, types.UnionType) and value is not None:
        found = [_stray(arg, value) for arg in args if arg is not type(None)]
        return found[0] if found and all(found) else None
    if origin is tuple and isinstance(value, (list, tuple)):
        items = [args[0]] * len(value) if args[-1:] == (Ellipsis,) else list(args)
        return next((found for item, v in zip(items, value) if (found := _stray(item, v)) is not None), None)
    return None


def _strict_numbers(fields: Mapping[str, Any], data: Mapping[str, Any]) -> None:
    """Raise :class:`ParamError` naming the first of ``fields`` (name -> annotation) that ``data`` gives
    a number as a string or a bool, dotted through nested parameter dataclasses (``grid.size_m``). A
    nested pydantic model is not entered: it checks its own fields."""
    for name, ann in fields.items():
        if name not in data:
            continue
        value = data[name]
        if dataclasses.is_dataclass(ann) and isinstance(value, Mapping):
            try:
                _strict_numbers(typing.get_type_hints(ann), value)  # the core's modules use string annotations
            except ParamError as exc:
                raise ParamError(f"{name}.{exc.field}", exc.message) from None
        elif (found := _stray(ann, value)) is not None:
            stray, kind = found
            raise ParamError(name, f"must be {kind}, got {value!r}" if stray is value
                             else f"must hold numbers, got {stray!r} in {value!r}")


class Section(BaseModel):
    """A table of the configuration: frozen; an unknown key is an error; a number given as a string
    (``"0.3"``) or a bool is an error naming its key, though an int is a float."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    @model_validator(mode="before")
    @classmethod
    def _numbers_are_numbers(cls, data: Any) -> Any:
        if isinstance(data, Mapping):
            _strict_numbers({name: info.annotation for name, info in cls.model_fields.items()}, data)
        return data


#: Zenoh's link protocols whose address is ``host:port``; the others (``unixsock-stream/<path>``,
#: ``serial/<device>``, ``vsock/...``) are left for zenoh to judge.
PORT_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws")


def _check_endpoint(ep: str) -> None:
    """Raise ``ValueError`` unless ``ep`` is ``proto/address[?metadata][#config]`` with, for the
    protocols of :data:`PORT_PROTOCOLS`, an address ``host:port`` (``[v6]:port``), port in 1..65535.

    Zenoh accepts a port out of range until the session opens, and then fails at run time as if
    the network were at fault; checked here, it is a configuration error naming its key.
    """
    proto, _, rest = ep.partition("/")
    address = re.split(r"[?#]", rest, maxsplit=1)[0]
    if not proto or not address:
        raise ValueError(f"endpoints look like 'tcp/host:port', got {ep!r}")
    if proto.lower() not in PORT_PROTOCOLS:
        return
    if address.startswith("["):
        host, _, port = address[1:].partition("]")
        port = port[1:] if port.startswith(":") else ""
    else:
        host, _, port = address.rpartition(":")
        if ":" in host:
            raise ValueError(f"endpoint {ep!r}: an IPv6 address goes in brackets, {proto}/[addr]:port")
    if not host or not port:
        raise ValueError(f"endpoint {ep!r}: {proto} needs host:port")
    if not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ValueError(f"endpoint {ep!r}: the port must be in 1..65535, got {port!r}")


class ZenohSection(Section):
    """How to reach the Zenoh network.

    ``config_file`` is a standard zenoh JSON5 config (TLS, ACL, endpoints are the user's to set);
    ``mode``, ``connect``, ``listen`` and ``overrides`` are applied on top of it. Nothing set:
    Zenoh's embedded defaults (peer mode, multicast scouting).
    """

    config_file: str | None = Field(None, description="a zenoh JSON5 config file (TLS, access control, "
                                    "endpoints), the keys below applied on top",
                                    json_schema_extra={UNSET: "Zenoh's embedded defaults"})
    mode: Literal["peer", "client", "router"] | None = Field(None, description="zenoh mode: peer, client or router",
                                                             json_schema_extra={UNSET: "Zenoh's default, peer"})
    connect: list[str] = Field(default_factory=list,
                               description="zenoh endpoints to connect to, e.g. tcp/10.0.0.1:7447")
    listen: list[str] = Field(default_factory=list, description="zenoh endpoints to listen on, e.g. tcp/0.0.0.0:7447")
    overrides: dict[str, Any] = Field(default_factory=dict, description="extra zenoh config values by JSON5 path, "
                                      'e.g. {"scouting/multicast/enabled" = false}')

    split_lists = field_validator("connect", "listen", mode="before")(_split_list)

    @field_validator("connect", "listen")
    @classmethod
    def _endpoints(cls, value: list[str]) -> list[str]:
        for ep in value:
            _check_endpoint(ep)
        return value


class KeysSection(Section):
    """Zenoh keys (docs/design.md, section "Keys"). ``{ns}`` in a key is replaced by ``ns``."""

    ns: str = Field("robot", description="the namespace, put for {ns} in the keys below")
    cloud: str = Field("{ns}/ground_cloud", description="in: ground clouds, msgpack GroundCloud or CDR PointCloud2")
    pose: str = Field("{ns}/pose", description="in: vehicle poses, msgpack Pose or CDR PoseStamped / Odometry")
    tile_prefix: str = Field("{ns}/slope_map/tile", description="out: map tiles on {tile_prefix}/{layer}/{tx}/{ty}")
    latest: str = Field("{ns}/slope_map/latest", description="queryable: the whole window as a GridMap")
    costmap: str = Field("{ns}/slope_map/costmap", description="out: CDR nav_msgs/OccupancyGrid of the cost layer")
    grid_map: str = Field("{ns}/slope_map/grid_map", description="out: CDR grid_map_msgs/GridMap")
    speed_mask: str = Field("{ns}/slope_map/speed_mask", description="out: Nav2 SpeedFilter mask, CDR OccupancyGrid")
    speed_filter_info: str = Field("{ns}/slope_map/speed_filter_info",
                                   description="out: CDR nav2_msgs/CostmapFilterInfo naming the speed mask")
    status: str = Field("{ns}/slope_map/status", description="out: msgpack Status every publish.status_period_s")
    alive: str = Field("{ns}/slope_map/alive", description="liveliness token, declared while the service runs")
    exclusive: bool = Field(True, description="refuse to start while another service's token is up on alive "
                            "(false, or serve --share-namespace: share the namespace deliberately)")

    @field_validator("ns")
    @classmethod
    def _ns(cls, value: str) -> str:
        problem = _key_expr_problem(value)
        if problem is not None:
            raise ValueError(problem)
        return value

    @model_validator(mode="after")
    def _templates(self) -> KeysSection:
        for name in KEY_NAMES:
            template = getattr(self, name)
            try:
                key = template.format(ns=self.ns)
            except (KeyError, IndexError, ValueError) as exc:
                raise ParamError(name, f"only '{{ns}}' may be substituted, got {template!r} ({exc})") from None
            problem = _key_expr_problem(key)
            if problem is not None:
                raise ParamError(name, problem)
        return self

    def resolved(self) -> dict[str, str]:
        """Every key with ``{ns}`` substituted."""
        return {name: getattr(self, name).format(ns=self.ns) for name in KEY_NAMES}


class Extrinsic(Section):
    """A sensor's static pose in the vehicle frame: points in the sensor frame go to the
    vehicle frame by ``rotation`` (quaternion x, y, z, w) then ``translation`` (m)."""

    translation: tuple[float, float, float] = Field((0.0, 0.0, 0.0),
                                                   description="the sensor's origin in the vehicle frame (x, y, z), m")
    rotation: tuple[float, float, float, float] = Field(
        (0.0, 0.0, 0.0, 1.0), description="the sensor's orientation in the vehicle frame, quaternion (x, y, z, w)")

    @field_validator("translation")
    @classmethod
    def _finite_t(cls, value: tuple[float, float, float]) -> tuple[float, float, float]:
        if not all(math.isfinite(v) for v in value):
            raise ValueError(f"must be finite, got {value}")
        return value

    @field_validator("rotation")
    @classmethod
    def _unit_q(cls, value: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
        norm = math.sqrt(sum(v * v for v in value))
        if not math.isfinite(norm) or abs(norm - 1.0) > UNIT_QUATERNION_TOLERANCE:
            raise ValueError(f"must be a unit quaternion (x, y, z, w), got {value} (norm {norm:.6g})")
        return tuple(v / norm for v in value)  # type: ignore[return-value]


class CloudSource(Section):
    """One cloud input: a key (or a key expression, each distinct key then a source of its own)."""

    key: str = Field("{ns}/ground_cloud", description="Zenoh key or key expression the clouds arrive on; "
                     "{ns} is keys.ns; with a wildcard (robot/lidar/*) every distinct key is a source")
    name: str | None = Field(None, max_length=64, description="the source's name in Status",
                             json_schema_extra={UNSET: "its key"})
    frame: str | None = Field(None, description="frame_id to read the clouds in, whatever they say (a sensor "
                              "that stamps a wrong or empty frame)", json_schema_extra={UNSET: "the cloud's own"})
    extrinsic: Extrinsic | None = Field(None, description="the sensor's pose in the vehicle frame, for clouds in "
                                        "its frame", json_schema_extra={UNSET: "input.extrinsics by frame_id"})
    kind: Literal["ground", "raw"] = Field("ground", description="ground: the cloud is ground points already; "
                                           "raw: a whole LiDAR scan, ground segmented by the service")
    deskew: bool | None = Field(None, description="move each point by the sensor's motion between the cloud's "
                                "stamp and the point's own time (a scan taken while moving or turning)",
                                json_schema_extra={UNSET: "on when the cloud has a per-point time field (t, time, "
                                                          "timestamp, time_stamp or offset_time)"})
    topic: str | None = Field(None, description="the ROS 2 topic its clouds are recorded on, which a replayed bag's "
                              "clouds of that topic come from", json_schema_extra={
                                  UNSET: "the topic zenoh-bridge-ros2dds maps to its key (the key, or the key "
                                         "without {ns}/, with a leading /)"})

    @field_validator("key")
    @classmethod
    def _key(cls, value: str) -> str:
        if not value.strip() or value != value.strip() or value.startswith("/") or value.endswith("/"):
            raise ValueError(f"must be a Zenoh key expression like {{ns}}/lidar/front, got {value!r}")
        return value

    @field_validator("topic")
    @classmethod
    def _topic(cls, value: str | None) -> str | None:
        if value is not None and not re.fullmatch(r"/?[A-Za-z0-9_~{}/]+", value):
            raise ValueError(f"must be a ROS 2 topic name like /lidar/points, got {value!r}")
        return value

    @field_validator("name")
    @classmethod
    def _name(cls, value: str | None) -> str | None:
        if value is not None and not re.fullmatch(r"[A-Za-z0-9_.\-]+", value):
            raise ValueError(f"must be letters, digits, '_', '-' or '.', got {value!r}")
        return value

    @property
    def wildcard(self) -> bool:
        return "*" in self.key


class InputSection(Section):
    """How input clouds and poses are read."""

    pose_type: Literal["auto", "PoseStamped", "Odometry"] = Field(
        "auto", description="ROS 2 CDR pose type on the pose key (auto, PoseStamped or Odometry); msgpack: PoseStamped")
    map_frame: str = Field("odom", description="frame of the poses and the map; clouds in it are used as is")
    vehicle_frame: str = Field("base_link", description="frame the poses place; clouds in it are moved by the pose "
                               "at their stamp")
    extrinsics: dict[str, Extrinsic] = Field(
        default_factory=dict, description="static sensor poses in the vehicle frame, by the cloud's frame_id",
        json_schema_extra={ENTRY: "A sensor's static pose in the vehicle frame: points in the sensor frame go to "
                           "the vehicle frame by rotation (quaternion x, y, z, w) then translation (m)."})
    pose_buffer_len: int = Field(400, ge=2, le=100_000, description="poses kept to place clouds by interpolation")
    pose_tolerance_ms: float = Field(100.0, ge=0.0, le=60_000.0, description="how far in time a cloud that no two "
                                     "poses bracket (before the first, after the last, in a gap wider than "
                                     "pose_max_gap_ms) may be from the nearest pose, ms")
    # Unset, 5 Hz odometry bridges 600 ms, two lost poses in a row; until the period is observed
    # (4 poses buffered) the gap is 2 x pose_tolerance_ms.
    pose_max_gap_ms: float | None = Field(None, ge=0.0, le=60_000.0, description="the widest gap between two poses "
                                          "that a cloud between them is interpolated across, ms",
                                          json_schema_extra={UNSET: "max(2 x pose_tolerance_ms, 3 x the observed "
                                                             "pose period)"})
    # The pose period is the observed gap between pose stamps (the max gap until observed), or
    # between pose arrivals when longer; this margin covers delivery jitter.
    pose_wait_ms: float = Field(20.0, ge=0.0, le=1_000.0, description="the most a cloud newer than every pose waits "
                                "for a later pose beyond 1.5 observed pose periods, so it is interpolated "
                                "(0: never wait), ms")
    roughness_field: str = Field("roughness",
                                 description="the cloud field read as per-point roughness, if the cloud has it")
    max_points: int = Field(2_000_000, ge=1, description="most points a cloud may carry")
    max_payload_bytes: int = Field(256 * 1024 * 1024, ge=1024, description="longest input payload accepted, bytes")
    clouds: list[CloudSource] = Field(default_factory=list, description="the cloud sources, each with a "
                                      "latest-only slot of its own (empty: one source on keys.cloud)")
    ground_segmentation: SegmentationParams = Field(default_factory=SegmentationParams, description="how raw "
                                                    "clouds (a source of kind raw) are split into ground and the "
                                                    "rest; an unset sensor_height_m is the extrinsic's height")

    @field_validator("map_frame", "vehicle_frame")
    @classmethod
    def _frame(cls, value: str) -> str:
        if not value.strip():
            raise ValueError("must not be empty")
        return value

    @model_validator(mode="after")
    def _frames(self) -> InputSection:
        if self.map_frame == self.vehicle_frame:
            raise ValueError(f"map_frame and vehicle_frame must differ, both are {self.map_frame!r}")
        for frame in (self.map_frame, self.vehicle_frame):
            if frame in self.extrinsics:
                raise ParamError("extrinsics", f"{frame!r} is the map or vehicle frame, it has no extrinsic")
        names = [c.name or c.key for c in self.clouds]
        dup = next((n for n in names if names.count(n) > 1), None)
        if dup is not None:
            raise ParamError("clouds", f"two sources are named {dup!r}; give them distinct keys or names")
        return self


class PublishSection(Section):
    """What is published, and how often."""

    tile_layers: list[str] = Field(default_factory=lambda: ["slope", "lethal", "cost"],
                                   description="layers published as msgpack tiles on {tile_prefix}/{layer}/{tx}/{ty}")
    min_period_s: float = Field(0.0, ge=0.0, le=3600.0, description="minimum time between two map publications "
                                "(tiles, costmap, grid_map), s; 0 = every update")
    costmap: bool = Field(True, description="publish the cost layer as a CDR OccupancyGrid on keys.costmap")
    grid_map: bool = Field(True, description="publish a CDR GridMap of grid_map_layers on keys.grid_map")
    grid_map_layers: list[str] = Field(default_factory=lambda: ["slope", "slope_dir", "lethal", "cost"],
                                       description="layers of the GridMap published on keys.grid_map")
    speed_mask: bool = Field(True, description="the Nav2 SpeedFilter mask on keys.speed_mask with every map, and "
                             "its CostmapFilterInfo on keys.speed_filter_info every speed_filter_info_period_s "
                             "(only with core.traverse.enabled)")
    speed_filter_info_period_s: float = Field(1.0, gt=0.0, le=3600.0,
                                              description="how often the speed filter info is republished, s")
    speed_mask_topic: str | None = Field(None, description="the ROS 2 topic the bridge gives the mask, named in "
                                         "the filter info", json_schema_extra={
                                             UNSET: "keys.speed_mask without its {ns}, as the vehicle's "
                                             "zenoh-bridge-ros2dds with namespace = keys.ns names it"})
    status_period_s: float = Field(1.0, gt=0.0, le=3600.0, description="how often the Status is published, s")
    stale_after_s: float = Field(2.0, ge=0.0, le=3600.0, description="a map whose newest cloud arrived longer "
                                 "ago than this, s, is stale: cost, lethal, headings_blocked and speed_limit are "
                                 "published (once) and returned by latest as unknown, never as old free cells; "
                                 "0 = never stale")
    express: bool = Field(True, description="send map samples without batching (lower latency, more packets)")

    split_lists = field_validator("tile_layers", "grid_map_layers", mode="before")(_split_list)

    @field_validator("speed_mask_topic")
    @classmethod
    def _topic(cls, value: str | None) -> str | None:
        if value is not None and (not value.startswith("/") or any(c.isspace() for c in value) or len(value) < 2):
            raise ValueError(f"must be a ROS 2 topic name like /robot/slope_map/speed_mask, got {value!r}")
        return value

    @field_validator("tile_layers", "grid_map_layers")
    @classmethod
    def _layers(cls, value: list[str]) -> list[str]:
        for name in value:
            if name not in layers.ALL:
                raise ValueError(f"unknown layer {name!r}; layers are {', '.join(layers.ALL)}")
        if len(set(value)) != len(value):
            raise ValueError(f"a layer is listed twice: {value}")
        return value


_ROS_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


class Ros2Section(Section):
    """ROS 2 without a bridge: the service as an rmw_zenoh participant (README, "ROS 2 without a bridge")."""

    enabled: bool = Field(False, description="speak rmw_zenoh's dialect too: the CDR outputs as ROS 2 topics "
                          "/{key} (transient local where Nav2 asks for it), the cloud and pose keys read as "
                          "ROS 2 topics, /tf_static read for extrinsics, and a node with liveliness tokens; "
                          "the plain keys stay as they are")
    domain_id: int | None = Field(None, ge=0, le=232, description="the ROS domain of the keys and tokens",
                                  json_schema_extra={UNSET: "ROS_DOMAIN_ID, else 0"})
    node_name: str = Field("slopemap", description="the node's name in the ROS 2 graph")
    namespace: str = Field("/", description="the node's namespace ('/' or '/a/b'); the topics keep their own names")
    tf_static: bool = Field(True, description="read sensor extrinsics from /tf_static (input.extrinsics and a "
                            "source's extrinsic win over it)")

    @field_validator("node_name")
    @classmethod
    def _node_name(cls, value: str) -> str:
        if not _ROS_NAME.match(value):
            raise ValueError(f"a ROS 2 node name is letters, digits and '_', not starting with a digit, got {value!r}")
        return value

    @field_validator("namespace")
    @classmethod
    def _namespace(cls, value: str) -> str:
        if value != "/" and (not value.startswith("/") or value.endswith("/")
                             or not all(_ROS_NAME.match(p) for p in value.split("/")[1:])):
            raise ValueError(f"a ROS 2 namespace is '/' or '/a/b' (letters, digits, '_'), got {value!r}")
        return value


class ResetSection(Section):
    """When the map is discarded and started afresh."""

    pose_jump_m: float = Field(5.0, gt=0.0, description="reset when consecutive poses (or a cloud's pose and "
                               "the map's last) are farther apart than this, m")
    time_backwards_s: float = Field(1.0, ge=0.0, description="reset when a pose or cloud stamp is this much older "
                                    "than the newest seen, s (a replay restarted)")


class ComputeSection(Section):
    """How much of the computer the core may use."""

    # 1 by default: the service shares its cores with Zenoh's threads, segmentation workers and the
    # rest of the vehicle, and a second core gains only while it is free (README, Measured numbers).
    threads: int = Field(1, ge=0, le=256, description="threads an update may use: OpenCV's for the core's image "
                         "and elementwise kernels, the compiled kernels' for the hole fill, fusion and binning's "
                         "per-cell outputs (split on a map of 250k cells or more, the same map to the bit), and "
                         "numpy's BLAS threads (the points' rotations): 1 keeps an update on the worker thread "
                         "alone, 0 takes one per core")
    kernels: Literal["compiled", "numpy"] = Field("compiled", description="the core's binning, hole fill and "
                                                  "fusion loops: compiled (numba, compiled or loaded from its disk "
                                                  "cache before the service is ready) or numpy (the reference); "
                                                  "both give the same map to the bit")
    segmentation_workers: int = Field(0, ge=0, le=16, description="worker processes that segment raw clouds "
                                      "(sources of kind raw), each source always in the same one: 0 segments "
                                      "in the worker thread; one per raw source lets two sources use two cores. "
                                      "The map is the same to the bit; each process holds its own interpreter "
                                      "(README, Measured numbers)")


class LogSection(Section):
    """What the service logs."""

    level: Literal["DEBUG", "INFO", "WARNING", "ERROR"] = Field("INFO", description="log level: DEBUG, INFO, "
                                                                "WARNING or ERROR")
    rate_limit_s: float = Field(5.0, ge=0.0, description="the same warning (e.g. one bad input reason) at most "
                                "once per this many seconds")

    @field_validator("level", mode="before")
    @classmethod
    def _upper(cls, value: Any) -> Any:
        return value.upper() if isinstance(value, str) else value


class ServiceConfig(Section):
    """The whole configuration of ``slopemap serve`` (the file's ``[view]`` table is the view's:
    :class:`slopemap.config.view.ViewConfig`)."""

    core: CoreParams = Field(default_factory=CoreParams, description="Everything the method needs: the core's "
                             "parameters.")
    zenoh: ZenohSection = Field(default_factory=ZenohSection, description="How to reach the Zenoh network.")
    keys: KeysSection = Field(default_factory=KeysSection, description='Zenoh keys (docs/design.md, section '
                              '"Keys"). {ns} in a key is replaced by ns.')
    input: InputSection = Field(default_factory=InputSection, description="How input clouds and poses are read.")
    publish: PublishSection = Field(default_factory=PublishSection, description="What is published, and how often.")
    reset: ResetSection = Field(default_factory=ResetSection, description="When the map is discarded and started "
                                "afresh.")
    compute: ComputeSection = Field(default_factory=ComputeSection, description="How much of the computer the core "
                                    "may use.")
    log: LogSection = Field(default_factory=LogSection, description="What the service logs.")
    ros2: Ros2Section = Field(default_factory=Ros2Section, description="ROS 2 without a bridge: the service as "
                              "an rmw_zenoh participant.")

    @model_validator(mode="after")
    def _ros2_topics(self) -> ServiceConfig:
        if self.ros2.enabled:
            keys = self.keys.resolved()
            named = [("keys.pose", keys["pose"])] + [(f"keys.{k}", keys[k]) for k in
                                                    ("costmap", "grid_map", "speed_mask", "speed_filter_info")]
            if self.input.clouds:
                named += [("input.clouds", c.key.format(ns=self.keys.ns)) for c in self.input.clouds]
            else:
                named.append(("keys.cloud", keys["cloud"]))
            for where, key in named:
                if not all(_ROS_NAME.match(p) for p in key.split("/")):
                    raise ParamError(where, f"{key!r} is no ROS 2 topic with ros2.enabled: '/'-separated tokens "
                                     "of letters, digits and '_', none starting with a digit, no wildcards")
        return self

    @model_validator(mode="after")
    def _traverse_layers(self) -> ServiceConfig:
        if not self.core.traverse.enabled:
            for key in ("tile_layers", "grid_map_layers"):
                wanted = [n for n in getattr(self.publish, key) if n in layers.TRAVERSE]
                if wanted:
                    raise ParamError(f"publish.{key}", f"{wanted[0]} needs core.traverse.enabled = true")
        return self
