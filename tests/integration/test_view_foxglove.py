"""`slopemap view --foxglove`: a Foxglove WebSocket client subscribes to the Grid channel, decodes a
message with the schema the server advertised, and finds latest's cells in it.

The client offers both subprotocols: the Foxglove WebSocket protocol's ``foxglove.websocket.v1``
and ``foxglove.sdk.v1``, the name foxglove-sdk 0.30.3's server accepts (it refuses a handshake
offering only the former); the messages used here are the same in both.
"""

from __future__ import annotations

import asyncio
import base64
import json
import struct
import sys
import time
from pathlib import Path

import aiohttp
import numpy as np
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "browser"))

import svc  # noqa: E402
import viewharness as h  # noqa: E402
from slopemap.client import latest  # noqa: E402

PROTOCOLS = ("foxglove.websocket.v1", "foxglove.sdk.v1")
_NUMPY = {1: "u1", 2: "i1", 3: "<u2", 4: "<i2", 5: "<u4", 6: "<i4", 7: "<f4", 8: "<f8"}  # foxglove NumericType


def _message_class(channel: dict):
    """The protobuf class of a channel from its advertised FileDescriptorSet."""
    assert channel["encoding"] == "protobuf" and channel["schemaEncoding"] == "protobuf"
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


async def _grids(port: int, ns: str, stop_drive, seconds: float) -> tuple[dict, list]:
    """Subscribe to the Grid channel; stop the drive once one arrives; every Grid until it goes quiet."""
    grids = []
    async with aiohttp.ClientSession() as http, http.ws_connect(
            f"ws://127.0.0.1:{port}/", protocols=PROTOCOLS) as ws:
        assert ws.protocol in PROTOCOLS
        channels: dict[str, dict] = {}
        cls = None
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            try:
                msg = await ws.receive(timeout=1.5 if grids else max(0.1, deadline - time.monotonic()))
            except asyncio.TimeoutError:
                break  # quiet: the map stopped changing
            if msg.type == aiohttp.WSMsgType.TEXT:
                obj = json.loads(msg.data)
                if obj.get("op") == "advertise":
                    for ch in obj["channels"]:
                        channels[ch["topic"]] = ch
                    grid = channels.get(f"/{ns}/slope_map/grid")
                    if grid is not None and cls is None:
                        cls = _message_class(grid)
                        await ws.send_str(json.dumps({"op": "subscribe",
                                                      "subscriptions": [{"id": 1, "channelId": grid["id"]}]}))
            elif msg.type == aiohttp.WSMsgType.BINARY:
                op, sub_id, _ = struct.unpack_from("<BIQ", msg.data)
                if op == 1 and sub_id == 1:
                    grids.append(cls.FromString(msg.data[13:]))
                    stop_drive()
            else:
                break
    return channels, grids


def _layer(grid, name: str) -> np.ndarray:
    field = next(f for f in grid.fields if f.name == name)
    rows = len(grid.data) // grid.row_stride
    raw = np.frombuffer(grid.data, np.uint8).reshape(rows, grid.column_count, grid.cell_stride)
    width = np.dtype(_NUMPY[field.type]).itemsize
    return raw[:, :, field.offset:field.offset + width].copy().view(_NUMPY[field.type])[..., 0]


def test_foxglove_client_gets_the_grid_of_latest(tmp_path):
    fox_port = svc.free_port()
    port, proc, session = h.serve(tmp_path / "service.log")
    view = drive = None
    try:
        view = h.ViewProcess(port, tmp_path / "view.log", "--foxglove", "--foxglove-port", str(fox_port))
        drive = h.Drive(session, h.sim_frames())
        drive.start()
        channels, grids = asyncio.run(_grids(fox_port, h.NS, drive.stop_event.set, 20.0))
        drive.stop()
        assert {f"/{h.NS}/slope_map/grid", f"/{h.NS}/tf", f"/{h.NS}/vehicle", f"/{h.NS}/slope_map/status"} <= set(channels)
        assert channels[f"/{h.NS}/tf"]["schemaName"] == "foxglove.FrameTransform"
        assert channels[f"/{h.NS}/vehicle"]["schemaName"] == "foxglove.SceneUpdate"
        assert grids, "no Grid message:\n" + view.log_text()
        grid = grids[-1]
        m = latest(session, f"{h.NS}/slope_map/latest", layers=["slope", "lethal"], timeout_s=5)
        assert grid.frame_id == "odom" and grid.cell_size.x == m.resolution_m
        assert {"slope", "lethal", "cost"} <= {f.name for f in grid.fields}
        r = m.resolution_m
        # the grid's pose is its cell [0, 0] min corner: line it up with latest's window by lattice index
        dx = round(m.origin_m[0] / r) - round(grid.pose.position.x / r)
        dy = round(m.origin_m[1] / r) - round(grid.pose.position.y / r)
        slope = _layer(grid, "slope")
        rows, cols = m.shape
        assert abs(dx) < 3 and abs(dy) < 3
        ours = slope[max(dy, 0):rows + min(dy, 0), max(dx, 0):cols + min(dx, 0)]
        theirs = m.layers["slope"][max(-dy, 0):rows + min(-dy, 0), max(-dx, 0):cols + min(-dx, 0)]
        known = np.isfinite(theirs)
        assert known.sum() > 1000
        np.testing.assert_array_equal(ours[known], theirs[known])
        assert np.isnan(ours[~known]).all()
        assert view.proc.poll() is None
    finally:
        h.close_all(drive, view, session, proc)
