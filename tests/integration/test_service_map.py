"""The service end to end on loopback: ramp clouds and poses in, the map out (get, tiles, CDR)."""

from __future__ import annotations

import time

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

import svc
from slopemap import wire
from slopemap.core.layers import CONTRACT

NS = "robot"
SLOPE_DEG = 10.0


def _drive_ramp(session, n_clouds: int = 3, ns: str = NS, period_s: float = 0.15):
    """Poses every 50 ms around each cloud, the vehicle at the origin; returns the stamps used."""
    xyz = svc.ramp_cloud(slope_deg=SLOPE_DEG)
    t0 = time.time_ns()
    stamps = []
    for i in range(n_clouds):
        stamp = t0 + i * 100_000_000
        for dt in (-50_000_000, 0, 50_000_000):
            svc.put_pose(session, f"{ns}/pose", svc.pose_at(stamp + dt))
        time.sleep(0.02)
        svc.put_cloud(session, f"{ns}/ground_cloud", xyz, stamp)
        stamps.append(stamp)
        time.sleep(period_s)
    return stamps


def _latest(session, parameters="", ns=NS):
    def got():
        replies = svc.get_latest(session, f"{ns}/slope_map/latest", parameters)
        return replies if replies and replies[0].ok is not None else None
    replies = svc.wait_for(got, timeout=10)
    assert replies, "no reply from latest"
    return replies[0].ok


def test_ramp_slope_and_latest_query(service):
    proc, session = service()
    _drive_ramp(session)
    sample = _latest(session)
    assert str(sample.encoding).startswith("application/msgpack")
    gm = wire.decode_grid_map_msgpack(sample.payload.to_bytes())
    arrays = wire.grid_map_arrays(gm)
    assert set(arrays) >= set(CONTRACT)
    slope = np.degrees(arrays["slope"])
    known = np.isfinite(slope)
    assert known.sum() > 0.3 * slope.size  # the ramp covers 30 m x 30 m of the 50 m window
    # inside the ramp's footprint (15 m around the vehicle), away from its edges
    rows, cols = slope.shape
    r = gm.resolution
    yy, xx = np.mgrid[0:rows, 0:cols]
    x = gm.origin.x + (xx + 0.5) * r
    y = gm.origin.y + (yy + 0.5) * r
    inner = (np.abs(x) < 12) & (np.abs(y) < 12)
    assert np.all(known[inner])
    assert np.max(np.abs(slope[inner] - SLOPE_DEG)) < 0.5
    # the ascent is towards +x
    direction = np.degrees(arrays["slope_dir"][inner])
    assert np.max(np.abs(direction)) < 2.0

    # parameters: a subset of layers, and CDR
    sub = wire.grid_map_arrays(wire.decode_grid_map_msgpack(_latest(session, "layers=slope,cost").payload.to_bytes()))
    assert set(sub) == {"slope", "cost"}
    cdr = _latest(session, "format=cdr;layers=slope")
    assert str(cdr.encoding).startswith("application/cdr")
    msg, cdr_layers = wire.decode_grid_map_cdr(cdr.payload.to_bytes())
    assert set(cdr_layers) == {"slope"}
    np.testing.assert_allclose(cdr_layers["slope"], arrays["slope"], equal_nan=True)

    # bad parameters: an error reply that says why
    for params, reason in (("layers=slope,nope", "nope"), ("format=json", "json")):
        replies = svc.get_latest(session, f"{NS}/slope_map/latest", params)
        assert len(replies) == 1 and replies[0].err is not None
        assert reason in replies[0].err.payload.to_string()
    assert proc.stop() == 0


def test_tiles_and_costmap(service):
    # Not stale while the test reads: a stale map's cost is unknown, in the latest and in one more costmap.
    proc, session = service("--set", "publish.tile_layers=slope,cost,lethal", "--set", "publish.stale_after_s=60")
    tiles = svc.Collector()
    costmaps = svc.Collector()
    subs = [session.declare_subscriber(f"{NS}/slope_map/tile/**", tiles),
            session.declare_subscriber(f"{NS}/slope_map/costmap", costmaps)]
    time.sleep(0.3)
    _drive_ramp(session, n_clouds=2, period_s=0.5)
    assert svc.wait_for(lambda: len(costmaps.items()) >= 2, timeout=10)
    time.sleep(0.3)
    by_seq: dict[int, list] = {}
    for key, payload, encoding, _ in tiles.items():
        assert encoding.startswith("application/msgpack")
        tile = wire.decode_tile_msgpack(payload)
        parts = key.split("/")
        assert parts[:3] == [NS, "slope_map", "tile"]
        layer, tx, ty = parts[3], int(parts[4]), int(parts[5])
        assert (tile.layer, tile.tx, tile.ty) == (layer, tx, ty)
        assert tile.origin.x == pytest.approx(tx * tile.tile_size * tile.resolution)
        assert tile.origin.y == pytest.approx(ty * tile.tile_size * tile.resolution)
        by_seq.setdefault(tile.seq, []).append((layer, tx, ty))
    assert sorted(by_seq) == [1, 2]
    # every update publishes every layer over the same set of tiles, covering the window
    for seq, keys in by_seq.items():
        assert len(keys) == len(set(keys))
        per_layer = {layer: {(tx, ty) for lay, tx, ty in keys if lay == layer} for layer in ("slope", "cost", "lethal")}
        assert per_layer["slope"] == per_layer["cost"] == per_layer["lethal"]
        assert len(per_layer["slope"]) >= 4  # 167 cells of 128-cell tiles around the origin: 2 or 3 a side

    # the CDR OccupancyGrid decodes with rosbags and matches the msgpack cost layer of the same update
    store = get_typestore(Stores.ROS2_HUMBLE)
    gm = wire.decode_grid_map_msgpack(_latest(session, "layers=cost").payload.to_bytes())
    grids = []
    for _, payload, encoding, _ in costmaps.items():
        assert encoding.startswith("application/cdr")
        assert payload[:4] == b"\x00\x01\x00\x00"
        grids.append(store.deserialize_cdr(payload, "nav_msgs/msg/OccupancyGrid"))
    (grid,) = [g for g in grids if (g.header.stamp.sec, g.header.stamp.nanosec) == (gm.header.stamp.sec,
                                                                                    gm.header.stamp.nanosec)]
    assert grid.header.frame_id == "odom"
    cost = wire.grid_map_arrays(gm)["cost"]
    assert (grid.info.height, grid.info.width) == cost.shape
    np.testing.assert_array_equal(np.asarray(grid.data, dtype=np.int8).reshape(cost.shape), cost)
    assert grid.info.resolution == pytest.approx(gm.resolution)
    assert grid.info.origin.position.x == pytest.approx(gm.origin.x)
    assert grid.info.origin.position.y == pytest.approx(gm.origin.y)
    for sub in subs:
        sub.undeclare()
    assert proc.stop() == 0
