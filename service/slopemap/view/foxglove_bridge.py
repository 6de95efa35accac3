"""The live map for Foxglove: a Foxglove WebSocket server (the official ``foxglove-sdk``) fed
from the view's namespaces.

Channels, per namespace ``ns`` (map frame ``input.map_frame``, vehicle frame
``input.vehicle_frame``, by default ``odom`` and ``base_link``):

- ``/{ns}/slope_map/grid``: ``foxglove.Grid``, the whole window, one field per layer held (the
  contract dtypes: float32 NaN unknown, uint8 255 unknown, int8 -1 unknown, uint16 0xFFFF
  unknown); its pose is the min corner of cell [0, 0] in the map frame, rows along +y;
- ``/{ns}/tf``: ``foxglove.FrameTransform`` map frame -> vehicle frame;
- ``/{ns}/vehicle``: ``foxglove.SceneUpdate``, the vehicle as a box with a heading arrow;
- ``/{ns}/slope_map/status``: the service's Status as JSON, and ``alive`` (the liveliness token
  seen), with the JSON Schema ``slopemap.Status`` (:func:`status_schema`).

The SDK's server listens on a loopback port of its own; the Foxglove port is a relay that
accepts the protocol's ``foxglove.websocket.v1`` as well as the SDK's ``foxglove.sdk.v1``
(:mod:`slopemap.view.foxglove_proxy`).

At most ``view.max_rate_hz`` grids a second per namespace, and only when a tile changed.
"""

from __future__ import annotations

import json
import logging
import threading
import time

import numpy as np

import foxglove
from foxglove.channels import FrameTransformChannel, GridChannel, SceneUpdateChannel
from foxglove.messages import (
    ArrowPrimitive,
    Color,
    CubePrimitive,
    FrameTransform,
    Grid,
    PackedElementField,
    PackedElementFieldNumericType,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    Timestamp,
    Vector2,
    Vector3,
)

from slopemap import wire
from slopemap.core import layers as L
from slopemap.view.foxglove_proxy import SubprotocolRelay

log = logging.getLogger("slopemap.view")
_NUMERIC = {"float32": PackedElementFieldNumericType.Float32, "uint8": PackedElementFieldNumericType.Uint8,
            "int8": PackedElementFieldNumericType.Int8, "uint16": PackedElementFieldNumericType.Uint16}
#: The vehicle as drawn in Foxglove: a box this size, m (length, width, height).
VEHICLE_BOX_M = (2.0, 1.2, 1.0)


def _stamp(ns: int) -> Timestamp:
    return Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)


def grid_message(arrays: dict[str, np.ndarray], origin_m: tuple[float, float], resolution_m: float,
                 frame_id: str, stamp_ns: int) -> Grid:
    """A ``foxglove.Grid`` of window-sized ``(rows, cols)`` layers (row = y, row 0 at the smallest
    y), packed cell by cell in :data:`slopemap.core.layers.ALL` order, little-endian."""
    names = [n for n in L.ALL if n in arrays]
    rows, cols = next(iter(arrays.values())).shape
    dtype = np.dtype([(n, L.DTYPE[n].newbyteorder("<")) for n in names])  # packed: no padding
    packed = np.empty((rows, cols), dtype=dtype)
    for n in names:
        packed[n] = arrays[n]
    fields = [PackedElementField(name=n, offset=dtype.fields[n][1], type=_NUMERIC[L.DTYPE[n].name]) for n in names]
    return Grid(timestamp=_stamp(stamp_ns), frame_id=frame_id,
                pose=Pose(position=Vector3(x=origin_m[0], y=origin_m[1], z=0.0),
                          orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
                column_count=cols, cell_size=Vector2(x=resolution_m, y=resolution_m),
                row_stride=cols * dtype.itemsize, cell_stride=dtype.itemsize, fields=fields, data=packed.tobytes())


#: The status channel's schema name (and its JSON Schema's title).
STATUS_SCHEMA_NAME = "slopemap.Status"


def status_schema() -> dict:
    """The JSON Schema of the status channel's messages: the wire Status's (as in
    ``schemas/Status.schema.json``) with ``alive`` (bool: the service's liveliness token seen),
    titled :data:`STATUS_SCHEMA_NAME`."""
    from slopemap.wire.messages import Status
    from slopemap.wire.schemas import schema_of

    schema = schema_of(Status)
    schema["title"] = STATUS_SCHEMA_NAME
    schema["properties"] = {**schema["properties"], "alive": {
        "anyOf": [{"type": "boolean"}, {"type": "null"}], "title": "Alive",
        "description": "the service's liveliness token seen by the view (null: not yet known)"}}
    schema["required"] = [*schema.get("required", []), "alive"]
    return schema


def status_message(status, alive: bool | None) -> dict:
    """A wire Status as the status channel's JSON message (:func:`status_schema`)."""
    return wire.json_safe(status.model_dump(mode="json", by_alias=True)) | {"alive": alive}


class _Channels:
    def __init__(self, ns: str) -> None:
        self.grid = GridChannel(f"/{ns}/slope_map/grid")
        self.tf = FrameTransformChannel(f"/{ns}/tf")
        self.scene = SceneUpdateChannel(f"/{ns}/vehicle")
        self.status = foxglove.Channel(
            f"/{ns}/slope_map/status", message_encoding="json",
            schema=foxglove.Schema(name=STATUS_SCHEMA_NAME, encoding="jsonschema",
                                   data=json.dumps(status_schema()).encode()))
        self.grid_version = -1
        self.vehicle_stamp = None
        self.status_at = None


class FoxgloveBridge:
    """Runs the Foxglove server next to the page server, publishing every namespace the view watches."""

    def __init__(self, server, host: str, port: int) -> None:
        self.view = server
        self.map_frame = server.cfg.input.map_frame
        self.vehicle_frame = server.cfg.input.vehicle_frame
        self.period_s = 1.0 / server.view.max_rate_hz
        try:
            self.relay = SubprotocolRelay(host, port, 0)
        except OSError as exc:
            raise RuntimeError(exc.strerror or str(exc)) from None
        try:  # the SDK's server behind the relay, on loopback only
            self.ws = foxglove.start_server(name="slopemap", host="127.0.0.1", port=0)
        except Exception as exc:  # noqa: BLE001 - the SDK raises its own types
            self.relay.close()
            raise RuntimeError(str(exc)) from None
        self.relay.upstream_port = self.ws.port
        self.port = self.relay.port
        self._channels: dict[str, _Channels] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="view-foxglove", daemon=True)

    def start(self) -> None:
        self.relay.start()
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(5)
        self.relay.close()
        self.ws.stop()

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            for ns, feed in list(self.view.feeds.items()):
                try:
                    self._publish(ns, feed)
                except (ValueError, TypeError, KeyError) as exc:  # never let one bad map end the bridge
                    log.warning("foxglove: %s: %s", ns, exc)

    def _publish(self, ns: str, feed) -> None:
        ch = self._channels.get(ns)
        if ch is None:
            ch = self._channels[ns] = _Channels(ns)
        now_ns = time.time_ns()
        window, r = feed.window, feed.store.resolution_m
        if window is not None and r is not None and feed.store.version != ch.grid_version:
            ch.grid_version = feed.store.version
            arrays = feed.store.window_layers(window, L.ALL)
            if arrays:
                ch.grid.log(grid_message(arrays, (window.ix0 * r, window.iy0 * r), r, self.map_frame, now_ns))
        v = feed.vehicle
        if v is not None and v["stamp_ns"] != ch.vehicle_stamp:
            ch.vehicle_stamp = v["stamp_ns"]
            qx, qy, qz, qw = v["q"]
            q = Quaternion(x=qx, y=qy, z=qz, w=qw)
            ch.tf.log(FrameTransform(timestamp=_stamp(v["stamp_ns"]), parent_frame_id=self.map_frame,
                                     child_frame_id=self.vehicle_frame,
                                     translation=Vector3(x=v["x"], y=v["y"], z=v["z"]), rotation=q))
            length, width, height = VEHICLE_BOX_M
            pose = Pose(position=Vector3(x=v["x"], y=v["y"], z=v["z"] + height / 2), orientation=q)
            colour = Color(r=20 / 255, g=140 / 255, b=230 / 255, a=0.9)
            ch.scene.log(SceneUpdate(entities=[SceneEntity(
                timestamp=_stamp(v["stamp_ns"]), frame_id=self.map_frame, id="vehicle",
                cubes=[CubePrimitive(pose=pose, size=Vector3(x=length, y=width, z=height), color=colour)],
                arrows=[ArrowPrimitive(pose=pose, shaft_length=length, shaft_diameter=0.15, head_length=0.6,
                                       head_diameter=0.4, color=colour)])]))
        s = feed.status
        if s is not None and feed.status_message is not None and s.get("received_s") != ch.status_at:
            ch.status_at = s.get("received_s")
            ch.status.log(status_message(feed.status_message, feed.alive))
