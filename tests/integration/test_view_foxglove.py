"""`slopemap view --foxglove`: a Foxglove WebSocket client subscribes to the Grid channel, decodes a
message with the schema the server advertised, and finds latest's cells in it; the official client
(``@foxglove/ws-protocol``, from the npm registry, run by node), offering only the protocol's
``foxglove.websocket.v1``, gets the grid, the transform, the vehicle and the Status; the view's
log lines read like the service's.

The first client offers both subprotocols, the protocol's ``foxglove.websocket.v1`` and the SDK's
``foxglove.sdk.v1``; the view accepts either (the messages are the same in both).
"""

from __future__ import annotations

import asyncio
import base64
import json
import os
import re
import shutil
import struct
import subprocess
import sys
import time
from pathlib import Path

import aiohttp
import numpy as np
import pytest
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


#: The official client and the WebSocket it runs on, pinned: installed once into a cache folder.
NODE_PACKAGES = ("@foxglove/ws-protocol@0.8.0", "ws@8.23.4")
CLIENT_JS = Path(__file__).parent / "foxglove" / "client.js"


@pytest.fixture(scope="module")
def official_client():
    """``(node, node_modules folder)`` of the official Foxglove client, installed with npm into
    ``$XDG_CACHE_HOME/slopemap-tests`` (default ``~/.cache``) on first use. Skips without node or
    npm, except under ``CI=true`` (.ci/run installs them)."""
    node, npm = shutil.which("node"), shutil.which("npm")
    if node is None or npm is None:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail("no node or npm on PATH, and CI=true: .ci/run installs them (apt-get install nodejs npm)")
        pytest.skip("no node or npm on PATH (apt-get install nodejs npm): the official Foxglove client cannot run")
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "slopemap-tests"
    root = cache / ("node-" + "-".join(p.strip("@").replace("/", "_").replace("@", "") for p in NODE_PACKAGES))
    modules = root / "node_modules"
    if not (modules / "@foxglove" / "ws-protocol" / "package.json").is_file():
        root.mkdir(parents=True, exist_ok=True)
        subprocess.run([npm, "install", "--no-audit", "--no-fund", "--loglevel=error", "--prefix", str(root),
                        *NODE_PACKAGES], check=True, timeout=300, capture_output=True)
    return node, modules


@pytest.fixture(scope="module")
def foxglove_view(tmp_path_factory):
    """``(view, session)``: ``slopemap view --foxglove`` of a service fed a simulated drive."""
    tmp = tmp_path_factory.mktemp("foxglove")
    port, proc, session = h.serve(tmp / "service.log")
    view = drive = None
    try:
        view = h.ViewProcess(port, tmp / "view.log", "--foxglove", "--foxglove-port", str(svc.free_port()))
        drive = h.Drive(session, h.sim_frames())
        drive.start()
        assert svc.wait_for(lambda: (view.stats() or {}).get("feeds", {}).get(h.NS, {}).get("tiles", 0) > 0,
                            timeout=15), view.log_text()
        yield view, session
    finally:
        h.close_all(drive, view, session, proc)


def _foxglove_port(view) -> int:
    found = re.search(r"Foxglove on ws://[^:]+:(\d+)", view.log_text())
    assert found, view.log_text()
    return int(found.group(1))


def _run_official_client(official_client, port: int, topics: list[str]) -> list[dict]:
    node, modules = official_client
    env = {**os.environ, "NODE_PATH": str(modules)}
    done = subprocess.run([node, str(CLIENT_JS), f"ws://127.0.0.1:{port}/", *topics], capture_output=True,
                          text=True, timeout=60, env=env)
    events = [json.loads(line) for line in done.stdout.splitlines() if line.strip()]
    assert done.returncode == 0, (done.stdout, done.stderr)
    return events


def test_the_official_client_offering_foxglove_websocket_v1_gets_grid_transform_vehicle_and_status(
        official_client, foxglove_view):
    view, session = foxglove_view
    topics = [f"/{h.NS}/slope_map/grid", f"/{h.NS}/tf", f"/{h.NS}/vehicle", f"/{h.NS}/slope_map/status"]
    events = _run_official_client(official_client, _foxglove_port(view), topics)
    assert events[0] == {"open": "foxglove.websocket.v1"}, events[:1]
    channels = {e["channel"]["topic"]: e["channel"] for e in events if "channel" in e}
    data = {e["topic"]: base64.b64decode(e["data"]) for e in events if "topic" in e}
    grid = _message_class(channels[topics[0]]).FromString(data[topics[0]])
    assert grid.frame_id == "odom" and grid.column_count > 0 and {"slope", "lethal"} <= {f.name for f in grid.fields}
    assert np.isfinite(_layer(grid, "slope")).sum() > 100
    tf = _message_class(channels[topics[1]]).FromString(data[topics[1]])
    assert (tf.parent_frame_id, tf.child_frame_id) == ("odom", "base_link")
    vehicle = _message_class(channels[topics[2]]).FromString(data[topics[2]])
    assert vehicle.entities[0].id == "vehicle" and len(vehicle.entities[0].cubes) == 1
    assert channels[topics[3]]["schemaName"] == "slopemap.Status"


def test_the_status_channel_advertises_the_slopemap_status_json_schema_its_messages_meet(
        official_client, foxglove_view):
    view, _ = foxglove_view
    topic = f"/{h.NS}/slope_map/status"
    events = _run_official_client(official_client, _foxglove_port(view), [topic])
    channel = next(e["channel"] for e in events if "channel" in e)
    assert (channel["schemaName"], channel["schemaEncoding"], channel["encoding"]) == \
        ("slopemap.Status", "jsonschema", "json")
    schema = json.loads(channel["schema"])
    assert schema["title"] == "slopemap.Status" and schema["properties"]["schema"]["const"] == "slopemap.Status/1"
    status = json.loads(base64.b64decode(next(e["data"] for e in events if "data" in e)))
    try:
        import jsonschema
    except ImportError:
        assert set(schema["required"]) <= set(status) and set(status) <= set(schema["properties"]), status
        assert status["alive"] is True and status["counters"]["clouds_processed"] >= 1
    else:
        jsonschema.validate(status, schema)


def test_the_views_log_lines_have_the_services_format(foxglove_view):
    view, _ = foxglove_view
    line = re.compile(r"^\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{3} (DEBUG|INFO|WARNING|ERROR|CRITICAL) [\w.]+: ")
    logged = [x for x in view.log_text().splitlines() if x and not x.startswith("slopemap view: ")]
    assert any("foxglove" in x for x in logged), logged
    assert logged and all(line.match(x) for x in logged), logged
