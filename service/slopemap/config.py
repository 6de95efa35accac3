"""The service's configuration: one frozen pydantic model tree.

Values are merged in this order, later wins: defaults, a TOML file, ``SLOPEMAP_*`` environment
variables (``SLOPEMAP_CORE__LETHAL__LETHAL_SLOPE_DEG=20``: double underscore = one level of
nesting, values read as TOML scalars, else as plain strings), then command-line flags. Every
value remembers where it came from, so ``slopemap config`` can say so.

An unknown key or a bad value raises :class:`ConfigError`, whose message names the full dotted
key (``core.lethal.lethal_slope_deg: must be in (0, 90) deg, got 120.0``).

The method's parameters (``core``) are :class:`slopemap.core.params.CoreParams`, embedded as is.
"""

from __future__ import annotations

import json
import math
import os
import re
import tomllib
from collections.abc import Iterable, Mapping
from typing import Any, Literal

import pydantic
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from slopemap.core import layers as L
from slopemap.core.params import CoreParams

ENV_PREFIX = "SLOPEMAP_"
#: Environment variable naming the TOML file (read when ``--config`` is not given).
ENV_CONFIG_FILE = "SLOPEMAP_CONFIG"

Source = Literal["default", "file", "env", "flag"]

_FROZEN = ConfigDict(extra="forbid", frozen=True)
_KEY_CHUNK = re.compile(r"^[^/*$#?\s]+$")
#: the configurable keys of section ``keys``, besides ``ns``
KEY_NAMES = ("cloud", "pose", "tile_prefix", "latest", "costmap", "grid_map", "status", "alive")


class ConfigError(ValueError):
    """A configuration problem; ``str()`` names the dotted key. Exit code 2."""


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
        if not math.isfinite(norm) or abs(norm - 1.0) > 1e-3:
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
    status_period_s: float = Field(1.0, gt=0.0, le=3600.0)
    #: a map whose newest cloud arrived longer ago than this, s, is stale: its ``cost`` and ``lethal``
    #: are published (once) and returned by ``latest`` as unknown (-1, 255), never as old free cells;
    #: 0 = never stale
    stale_after_s: float = Field(2.0, ge=0.0, le=3600.0)
    #: send map samples without batching (lower latency, more packets)
    express: bool = True

    split_lists = field_validator("tile_layers", "grid_map_layers", mode="before")(_split_list)

    @field_validator("tile_layers", "grid_map_layers")
    @classmethod
    def _layers(cls, value: list[str]) -> list[str]:
        for name in value:
            if name not in L.ALL:
                raise ValueError(f"unknown layer {name!r}; layers are {', '.join(L.ALL)}")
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


# --------------------------------------------------------------------------------------------
# Loading with provenance


class Loaded:
    """A validated config and, per dotted key of a leaf value, where it came from."""

    def __init__(self, config: ServiceConfig, sources: dict[str, Source]) -> None:
        self.config = config
        self.sources = sources

    def source_of(self, dotted: str) -> Source:
        """Source of ``dotted`` or of its nearest explicitly set parent; else ``default``."""
        key = dotted
        while key:
            if key in self.sources:
                return self.sources[key]
            key = key.rpartition(".")[0]
        return "default"


def parse_scalar(text: str) -> Any:
    """A value from an environment variable or ``--set``: TOML, then JSON, else the string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        pass
    try:
        return json.loads(text)
    except ValueError:
        return text


def _set_dotted(tree: dict[str, Any], dotted: str, value: Any) -> None:
    parts = dotted.split(".")
    node = tree
    for i, part in enumerate(parts[:-1]):
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ConfigError(f"{'.'.join(parts[:i + 1])}: is a value, cannot set {dotted}")
        node = child
    node[parts[-1]] = value


def _leaves(tree: Mapping[str, Any], prefix: str = "") -> Iterable[str]:
    for key, value in tree.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, Mapping) and value:
            yield from _leaves(value, dotted + ".")
        else:
            yield dotted


def _merge(base: dict[str, Any], top: Mapping[str, Any]) -> None:
    for key, value in top.items():
        if isinstance(value, Mapping) and isinstance(base.get(key), dict):
            _merge(base[key], value)
        else:
            base[key] = dict(value) if isinstance(value, Mapping) else value


def env_overrides(environ: Mapping[str, str]) -> dict[str, Any]:
    """The ``SLOPEMAP_A__B=v`` variables as a nested dict ``{a: {b: v}}``."""
    tree: dict[str, Any] = {}
    for name in sorted(environ):
        if not name.startswith(ENV_PREFIX) or name == ENV_CONFIG_FILE:
            continue
        dotted = ".".join(part.lower() for part in name[len(ENV_PREFIX):].split("__"))
        if not dotted or any(not part for part in dotted.split(".")):
            raise ConfigError(f"environment variable {name}: empty key part")
        _set_dotted(tree, dotted, parse_scalar(environ[name]))
    return tree


def _format_error(err: Mapping[str, Any]) -> str:
    loc = [str(part) for part in err["loc"]]
    msg = str(err["msg"])
    kind = err["type"]
    if kind in ("extra_forbidden", "unexpected_keyword_argument"):
        return f"unknown key: {'.'.join(loc)}"
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, "):]
        # core.params raise "name must be ...": move the name into the key.
        match = re.match(r"^([a-z_][a-z0-9_]*) (must .*)$", msg, re.S)
        if match:
            if not loc or loc[-1] != match.group(1):
                loc.append(match.group(1))
            msg = match.group(2)
        else:
            match = re.match(r"^([a-z_][a-z0-9_]*): (.*)$", msg, re.S)
            if match and match.group(1) in (*KEY_NAMES, "extrinsics"):
                loc.append(match.group(1))
                msg = match.group(2)
    elif "input" in err and kind not in ("missing",):
        msg = f"{msg}, got {err['input']!r}"
    return f"{'.'.join(loc) or '(top level)'}: {msg}"


def validate(tree: Mapping[str, Any]) -> ServiceConfig:
    """A :class:`ServiceConfig` from a nested dict, or :class:`ConfigError` naming the key."""
    try:
        return ServiceConfig.model_validate(tree)
    except pydantic.ValidationError as exc:
        raise ConfigError("; ".join(_format_error(e) for e in exc.errors())) from None


def read_toml(path: str) -> dict[str, Any]:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"config file not found: {path}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {path}: not valid TOML: {exc}") from None
    except OSError as exc:
        raise ConfigError(f"config file {path}: {exc.strerror}") from None


def load(
    *,
    file: str | None = None,
    environ: Mapping[str, str] | None = None,
    flags: Mapping[str, Any] | None = None,
) -> Loaded:
    """Merge defaults, ``file`` (else ``$SLOPEMAP_CONFIG``), the environment and ``flags``.

    Args:
        file: TOML file path, or None.
        environ: environment to read ``SLOPEMAP_*`` from (default: ``os.environ``).
        flags: dotted key -> value from the command line.

    Raises:
        ConfigError: naming the dotted key of the first problems found.
    """
    environ = os.environ if environ is None else environ
    file = file or environ.get(ENV_CONFIG_FILE) or None
    sources: dict[str, Source] = {}
    tree: dict[str, Any] = {}
    layers: list[tuple[Source, Mapping[str, Any]]] = []
    if file:
        layers.append(("file", read_toml(file)))
    layers.append(("env", env_overrides(environ)))
    flag_tree: dict[str, Any] = {}
    for dotted, value in (flags or {}).items():
        _set_dotted(flag_tree, dotted, value)
    layers.append(("flag", flag_tree))
    for source, layer in layers:
        _merge(tree, layer)
        for dotted in _leaves(layer):
            # a later layer replacing a table replaces the sources below it
            for key in [k for k in sources if k.startswith(dotted + ".")]:
                del sources[key]
            sources[dotted] = source
    return Loaded(validate(tree), sources)


# --------------------------------------------------------------------------------------------
# TOML output


_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def _toml_key(key: str) -> str:
    return key if _BARE.match(key) else json.dumps(key)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{_toml_key(str(k))} = {_toml_value(v)}" for k, v in value.items()) + "}"
    if value is None:
        raise TypeError("None has no TOML form")
    return json.dumps(str(value))


def to_toml(loaded: Loaded, *, annotate: bool = True) -> str:
    """The effective configuration as TOML; with ``annotate``, each value's source as a comment.

    Unset optional values (None) are written as comments, since TOML has no null.
    """
    data = loaded.config.model_dump(mode="python")
    out: list[str] = []

    def emit_table(path: list[str], table: Mapping[str, Any]) -> None:
        scalars = [(k, v) for k, v in table.items() if not (isinstance(v, Mapping) and _is_table(path + [k], v))]
        tables = [(k, v) for k, v in table.items() if isinstance(v, Mapping) and _is_table(path + [k], v)]
        if path and (scalars or not tables):
            out.append("")
            out.append("[" + ".".join(_toml_key(p) for p in path) + "]")
        for key, value in scalars:
            dotted = ".".join(path + [key])
            note = f"  # {loaded.source_of(dotted)}" if annotate else ""
            if value is None:
                out.append(f"# {_toml_key(key)} =   (unset){note}")
            else:
                out.append(f"{_toml_key(key)} = {_toml_value(value)}{note}")
        for key, value in tables:
            emit_table(path + [key], value)

    emit_table([], data)
    return "\n".join(out).lstrip("\n") + "\n"


def _is_table(path: list[str], value: Mapping[str, Any]) -> bool:
    # zenoh.overrides keys are zenoh paths with '/', kept inline; everything else nests as tables.
    return path != ["zenoh", "overrides"] and (bool(value) or len(path) <= 2)
