"""Raw clouds (a source of kind raw): the pipeline segments them, and what is not ground never
reaches the slope map; a raw cloud outside its sensor's frame is refused with the reason."""

from __future__ import annotations

import logging
import math

import numpy as np

from slopemap import wire
from slopemap.config import load
from slopemap.core.pose import Pose
from slopemap.pipeline import Counters, Pipeline, UpdateTimes, sources_of

T0 = 1_700_000_000_000_000_000
SENSOR_Z = 1.8


def _scan() -> np.ndarray:
    """A 64-ring scan from 1.8 m over flat ground with a 4.5 x 1.8 x 1.5 m box 6 m ahead, sensor frame."""
    elev = np.radians(np.linspace(-25.0, -1.0, 64))[:, None]
    az = np.radians(np.arange(0.0, 360.0, 0.25))[None, :]
    d = np.stack(np.broadcast_arrays(np.cos(elev) * np.cos(az), np.cos(elev) * np.sin(az), np.sin(elev)), -1)
    d = d.reshape(-1, 3)
    r = -SENSOR_Z / d[:, 2]  # to the ground
    p = d * r[:, None]
    in_box = (p[:, 0] > 3.75) & (p[:, 0] < 8.25) & (np.abs(p[:, 1]) < 0.9)
    # rays that reach the box footprint hit its near face or top instead: put them on the top
    p[in_box, 2] = 1.5 - SENSOR_Z
    keep = np.hypot(p[:, 0], p[:, 1]) < 20.0
    return p[keep].astype(np.float32)


def _run(kind: str, **extra):
    flags = {"input.clouds": [{"key": "{ns}/lidar", "name": "lidar", "frame": "lidar", "kind": kind,
                               "extrinsic": {"translation": [0.0, 0.0, SENSOR_Z]}}],
             "core.lethal.vegetation_filter": False, **extra}
    cfg = load(environ={}, flags=flags).config
    counters = Counters()
    p = Pipeline(cfg, counters, UpdateTimes(), logging.getLogger("slopemap.test"))
    (source,) = sources_of(cfg)
    for k in range(3):
        p.on_pose(wire.encode_pose_msgpack(Pose(T0 + k * 50_000_000, (0.0, 0.0, 0.0)), "odom"), "application/msgpack")
    snap = p.process_cloud(wire.encode_cloud_msgpack(_scan(), None, T0 + 50_000_000, "lidar"), source=source)
    return snap, counters


def test_a_raw_clouds_box_never_reaches_the_slope_map():
    raw, counters = _run("raw")
    ground, _ = _run("ground")
    assert raw is not None and ground is not None
    by = counters.by_source()["lidar"]
    assert by["points_segmented_other"] > 1000 and by["points_segmented_ground"] > 10 * by["points_segmented_other"]
    r = raw.resolution_m
    cx = raw.origin_m[0] + (np.arange(raw.shape[1]) + 0.5) * r
    cy = raw.origin_m[1] + (np.arange(raw.shape[0]) + 0.5) * r
    near_box = ((cx > 3.0) & (cx < 9.0))[None, :] & (np.abs(cy) < 1.6)[:, None]
    assert (ground.layers["lethal"][near_box] == 1).sum() >= 5  # as ground, the box's sides read as slopes
    assert not (raw.layers["lethal"][near_box] == 1).any()  # segmented, they never reach the map
    slope = raw.layers["slope"]
    assert np.nanmax(np.degrees(slope)) < 3.0 and math.isfinite(float(np.nanmedian(slope)))


def _lethal_near_box(snap) -> int:
    r = snap.resolution_m
    cx = snap.origin_m[0] + (np.arange(snap.shape[1]) + 0.5) * r
    cy = snap.origin_m[1] + (np.arange(snap.shape[0]) + 0.5) * r
    near_box = ((cx > 3.0) & (cx < 9.0))[None, :] & (np.abs(cy) < 1.6)[:, None]
    return int((snap.layers["lethal"][near_box] == 1).sum())


def test_a_roof_the_segmentation_calls_ground_is_taken_off_and_counted():
    # A plane band as wide as the box is tall: Patchwork++ calls the box's top ground.
    wide = {"input.ground_segmentation.th_dist_m": 2.0}
    unrefined, counters = _run("raw", **wide, **{"input.ground_segmentation.refine": False})
    assert _lethal_near_box(unrefined) >= 5 and counters.by_source()["lidar"]["points_refined_off"] == 0
    refined, counters = _run("raw", **wide)
    assert _lethal_near_box(refined) == 0
    assert counters.by_source()["lidar"]["points_refined_off"] > 1000


def test_a_raw_cloud_in_the_vehicle_frame_is_refused_with_the_reason():
    flags = {"input.clouds": [{"key": "{ns}/lidar", "kind": "raw"}]}
    cfg = load(environ={}, flags=flags).config
    counters = Counters()
    p = Pipeline(cfg, counters, UpdateTimes(), logging.getLogger("slopemap.test"))
    (source,) = sources_of(cfg)
    p.on_pose(wire.encode_pose_msgpack(Pose(T0, (0.0, 0.0, 0.0)), "odom"), "application/msgpack")
    assert p.process_cloud(wire.encode_cloud_msgpack(_scan(), None, T0, "base_link"), source=source) is None
    assert counters.by_source()[source.name] == {"clouds_rejected_raw_not_in_sensor_frame": 1}
    assert "sensor's frame" in p.last_error


def test_with_the_obstacle_layer_the_box_is_an_obstacle_and_lethal_in_the_cost():
    snap, _ = _run("raw", **{"core.obstacles.enabled": True, "core.obstacles.in_cost": True})
    r = snap.resolution_m
    cx = snap.origin_m[0] + (np.arange(snap.shape[1]) + 0.5) * r
    cy = snap.origin_m[1] + (np.arange(snap.shape[0]) + 0.5) * r
    top = ((cx > 4.0) & (cx < 8.0))[None, :] & (np.abs(cy) < 0.6)[:, None]
    far = ((cx < -3.0) & (cx > -10.0))[None, :] & (np.abs(cy) < 3.0)[:, None]
    obstacle, cost = snap.layers["obstacle"], snap.layers["cost"]
    assert (obstacle[top] == 1).mean() > 0.9 and np.all(cost[top & (obstacle == 1)] == 100)
    assert not np.any(obstacle[far] == 1) and np.any(obstacle[far] == 0)  # flat ground: nothing on it
