"""The service's configuration: one frozen pydantic model tree, validated like every message.

Each section is a model with ``extra="forbid"``, so an unknown key is an error; validators raise
``ValueError`` with a sentence, which :func:`slopemap.config.loading.validate` turns into a
:class:`~slopemap.config.errors.ConfigError` naming the full dotted key.

The method's parameters (``core``) are :class:`slopemap.core.params.CoreParams`, embedded as is.
"""

from __future__ import annotations

import math
import re
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from slopemap.core import layers
from slopemap.core.params import CoreParams
from slopemap.core.pose import UNIT_QUATERNION_TOLERANCE

_FROZEN = ConfigDict(extra="forbid", frozen=True)
_KEY_CHUNK = re.compile(r"^[^/*$#?\s]+$")
#: the configurable keys of section ``keys``, besides ``ns``
KEY_NAMES = ("cloud", "pose", "tile_prefix", "latest", "costmap", "grid_map", "speed_mask", "speed_filter_info",
             "status", "alive")


def _split_list(value: Any) -> Any:
    """Let a list be given as ``"a,b"`` (environment variables, ``--set``)."""
    if isinstance(value, str):
        return [part.strip() for part in value.split(",") if part.strip()]
    return value


def _check_key_expr(value: str, *, what: str) -> str:
    chunks = value.split("/")
    if not value or any(not _KEY_CHUNK.match(chunk) for chunk in chunks):
        raise ValueError(f"{what} must be a key of '/'-separated non-empty chunks without "
                         f"wildcards, '$', '#', '?' or spaces, got {value!r}")
    return value


class ZenohSection(BaseModel):
    """How to reach the Zenoh network.

    ``config_file`` is a standard zenoh JSON5 config (TLS, ACL, endpoints are the user's to set);
    ``mode``, ``connect``, ``listen`` and ``overrides`` are applied on top of it. Nothing set:
    Zenoh's embedded defaults (peer mode, multicast scouting).
    """

    model_config = _FROZEN

    config_file: str | None = None
    mode: Literal["peer", "client", "router"] | None = None
    connect: list[str] = Field(default_factory=list)
    listen: list[str] = Field(default_factory=list)
    #: extra zenoh config values by JSON5 path, e.g. ``{"scouting/multicast/enabled" = false}``
    overrides: dict[str, Any] = Field(default_factory=dict)

    split_lists = field_validator("connect", "listen", mode="before")(_split_list)

    @field_validator("connect", "listen")
    @classmethod
    def _endpoints(cls, value: list[str]) -> list[str]:
        for ep in value:
            if "/" not in ep:
                raise ValueError(f"endpoints look like 'tcp/host:port', got {ep!r}")
        return value


class KeysSection(BaseModel):
    """Zenoh keys (DESIGN.md section 3). ``{ns}`` in a key is replaced by ``ns``."""

    model_config = _FROZEN

    ns: str = "robot"
    cloud: str = "{ns}/ground_cloud"
    pose: str = "{ns}/pose"
    tile_prefix: str = "{ns}/slope_map/tile"
    latest: str = "{ns}/slope_map/latest"
    costmap: str = "{ns}/slope_map/costmap"
    grid_map: str = "{ns}/slope_map/grid_map"
    speed_mask: str = "{ns}/slope_map/speed_mask"
    speed_filter_info: str = "{ns}/slope_map/speed_filter_info"
    status: str = "{ns}/slope_map/status"
    alive: str = "{ns}/slope_map/alive"

    @field_validator("ns")
    @classmethod
    def _ns(cls, value: str) -> str:
        return _check_key_expr(value, what="ns")

    @model_validator(mode="after")
    def _templates(self) -> KeysSection:
        for name in KEY_NAMES:
            template = getattr(self, name)
            try:
                key = template.format(ns=self.ns)
            except (KeyError, IndexError, ValueError) as exc:
                raise ValueError(f"{name}: only '{{ns}}' may be substituted, got {template!r} ({exc})") from None
            try:
                _check_key_expr(key, what=name)
            except ValueError as exc:
                raise ValueError(str(exc)) from None
        return self

    def resolved(self) -> dict[str, str]:
        """Every key with ``{ns}`` substituted."""
        return {name: getattr(self, name).format(ns=self.ns) for name in KEY_NAMES}


class Extrinsic(BaseModel):
    """A sensor's static pose in the vehicle frame: points in the sensor frame go to the
    vehicle frame by ``rotation`` (quaternion x, y, z, w) then ``translation`` (m)."""

    model_config = _FROZEN

    translation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rotation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)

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


class InputSection(BaseModel):
    """How input clouds and poses are read."""

    model_config = _FROZEN

    #: ROS 2 CDR pose type on the pose key; msgpack poses are always PoseStamped
    pose_type: Literal["auto", "PoseStamped", "Odometry"] = "auto"
    map_frame: str = "odom"
    vehicle_frame: str = "base_link"
    #: static sensor poses in the vehicle frame, by the cloud's frame_id
    extrinsics: dict[str, Extrinsic] = Field(default_factory=dict)
    pose_buffer_len: int = Field(400, ge=2, le=100_000)
    #: how far in time a cloud may be from the nearest pose (or bridge a pose gap), ms
    pose_tolerance_ms: float = Field(100.0, ge=0.0, le=60_000.0)
    #: a cloud newer than every pose waits this long for a pose at or after its stamp, so it is
    #: placed by interpolation rather than by the last pose (0: never wait), ms
    pose_wait_ms: float = Field(20.0, ge=0.0, le=1_000.0)
    roughness_field: str = "roughness"
    max_points: int = Field(2_000_000, ge=1)
    max_payload_bytes: int = Field(256 * 1024 * 1024, ge=1024)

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
                raise ValueError(f"extrinsics: {frame!r} is the map or vehicle frame, it has no extrinsic")
        return self


class PublishSection(BaseModel):
    """What is published, and how often."""

    model_config = _FROZEN

    #: layers published as msgpack tiles on ``{tile_prefix}/{layer}/{tx}/{ty}``
    tile_layers: list[str] = Field(default_factory=lambda: ["slope", "lethal", "cost"])
    #: minimum time between two map publications (tiles, costmap, grid_map), s; 0 = every update
    min_period_s: float = Field(0.0, ge=0.0, le=3600.0)
    costmap: bool = True
    grid_map: bool = True
    grid_map_layers: list[str] = Field(default_factory=lambda: ["slope", "slope_dir", "lethal", "cost"])
    #: the Nav2 SpeedFilter mask on ``keys.speed_mask`` with every map, and its CostmapFilterInfo on
    #: ``keys.speed_filter_info`` every ``speed_filter_info_period_s`` (only with core.traverse.enabled)
    speed_mask: bool = True
    speed_filter_info_period_s: float = Field(1.0, gt=0.0, le=3600.0)
    #: the ROS 2 topic the bridge gives the mask, named in the filter info (default: keys.speed_mask
    #: without its "{ns}", as the vehicle's zenoh-bridge-ros2dds with namespace = keys.ns names it)
    speed_mask_topic: str | None = None
    status_period_s: float = Field(1.0, gt=0.0, le=3600.0)
    #: a map whose newest cloud arrived longer ago than this, s, is stale: what a planner acts on
    #: (``cost``, ``lethal``, ``headings_blocked``, ``speed_limit``) is published (once) and returned by
    #: ``latest`` as unknown, never as old free cells; 0 = never stale
    stale_after_s: float = Field(2.0, ge=0.0, le=3600.0)
    #: send map samples without batching (lower latency, more packets)
    express: bool = True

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


class ResetSection(BaseModel):
    """When the map is discarded and started afresh."""

    model_config = _FROZEN

    #: consecutive poses (or a cloud's pose and the map's last) farther apart than this, m
    pose_jump_m: float = Field(5.0, gt=0.0)
    #: a pose or cloud stamp this much older than the newest seen, s (a replay restarted)
    time_backwards_s: float = Field(1.0, ge=0.0)


class ComputeSection(BaseModel):
    """How much of the computer the core may use."""

    model_config = _FROZEN

    #: OpenCV threads for the core's image and elementwise kernels: 1 keeps an update on the
    #: worker thread alone (measured: about 10 % slower at 1M points than on two cores, the same at
    #: 100k), 0 leaves OpenCV's default of one per core
    threads: int = Field(1, ge=0, le=256)


class LogSection(BaseModel):
    model_config = _FROZEN

    level: Literal["DEBUG", "INFO", "WARNING", "ERROR"] = "INFO"
    #: the same warning (e.g. one bad input reason) at most once per this many seconds
    rate_limit_s: float = Field(5.0, ge=0.0)

    @field_validator("level", mode="before")
    @classmethod
    def _upper(cls, value: Any) -> Any:
        return value.upper() if isinstance(value, str) else value


class ServiceConfig(BaseModel):
    """The whole configuration of ``slopemap serve``."""

    model_config = _FROZEN

    core: CoreParams = Field(default_factory=CoreParams)
    zenoh: ZenohSection = Field(default_factory=ZenohSection)
    keys: KeysSection = Field(default_factory=KeysSection)
    input: InputSection = Field(default_factory=InputSection)
    publish: PublishSection = Field(default_factory=PublishSection)
    reset: ResetSection = Field(default_factory=ResetSection)
    compute: ComputeSection = Field(default_factory=ComputeSection)
    log: LogSection = Field(default_factory=LogSection)

    @model_validator(mode="after")
    def _traverse_layers(self) -> ServiceConfig:
        if not self.core.traverse.enabled:
            for key in ("tile_layers", "grid_map_layers"):
                wanted = [n for n in getattr(self.publish, key) if n in layers.TRAVERSE]
                if wanted:
                    raise ValueError(f"publish.{key}: {wanted[0]} needs core.traverse.enabled = true")
        return self
