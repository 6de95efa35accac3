"""A sweep taken while driving and turning, through the pipeline: with each point's time the map is
the terrain's; read with the stamp's pose alone, it is smeared."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest

from slopemap import wire
from slopemap.config import load
from slopemap.core import layers
from slopemap.core.pose import Pose, compose, quaternion_to_matrix, yaw_quaternion
from slopemap.pipeline import CloudInput, Counters, Pipeline, UpdateTimes

STAMP_NS = 1_000_000_000
SPEED_MPS, TURN_DEG_S, SWEEP_S = 3.0, 30.0, 0.1
MOUNT = Pose(0, (0.0, 0.0, 1.5))
POINT = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("t", "<u4")])


def terrain(x, y):
    return 0.5 * np.sin(1.3 * x) * np.cos(0.9 * y)


def vehicle_at(t_s: float) -> Pose:
    """Driving a 30 deg/s turn at 3 m/s from the origin, heading east at t = 0."""
    yaw = math.radians(TURN_DEG_S) * t_s
    radius = SPEED_MPS / math.radians(TURN_DEG_S)
    x, y = radius * math.sin(yaw), radius * (1 - math.cos(yaw))
    return Pose(STAMP_NS + int(round(t_s * 1e9)), (x, y, float(terrain(x, y))), yaw_quaternion(yaw))


def sweep() -> bytes:
    """One revolution over 0.1 s: column k measured at k/n of it from where the sensor then was."""
    rng = np.random.default_rng(4)
    columns, per_column = 360, 60
    pts = np.zeros((per_column, columns), POINT)
    for k in range(columns):
        t = SWEEP_S * k / columns
        sensor = compose(vehicle_at(t), MOUNT)
        azimuth = 2 * math.pi * k / columns + math.radians(TURN_DEG_S) * t  # the head spins in the vehicle
        reach = rng.uniform(3.0, 18.0, per_column)
        gx = sensor.position[0] + reach * math.cos(azimuth)
        gy = sensor.position[1] + reach * math.sin(azimuth)
        world = np.column_stack([gx, gy, terrain(gx, gy)])
        local = (world - np.asarray(sensor.position)) @ quaternion_to_matrix(sensor.orientation)
        pts["x"][:, k], pts["y"][:, k], pts["z"][:, k] = local.T
        pts["t"][:, k] = int(round(t * 1e9))
    return wire.encode_points_cdr(pts, STAMP_NS, "lidar")


def mapped(deskew: bool | None) -> tuple[np.ndarray, np.ndarray, Counters]:
    cfg = load(flags={"input.extrinsics": {"lidar": {"translation": [0.0, 0.0, 1.5]}}}).config
    counters = Counters()
    pipe = Pipeline(cfg, counters, UpdateTimes(), logging.getLogger("test"), block_for_poses=False)
    for k in range(-2, 14):  # poses at 100 Hz over the sweep and a little beyond
        pipe.on_pose(wire.encode_pose_msgpack(vehicle_at(k * 0.01), "odom"))
    snap = pipe.process_cloud(sweep(), source=CloudInput("lidar", "robot/lidar", deskew=deskew))
    assert snap is not None, pipe.last_error
    r = snap.resolution_m
    rows, cols = snap.shape
    x = (snap.origin_ix + np.arange(cols) + 0.5) * r
    y = (snap.origin_iy + np.arange(rows) + 0.5) * r
    truth = terrain(x[None, :], y[:, None])
    return snap.layers[layers.HEIGHT], truth, counters


def _error_m(height: np.ndarray, truth: np.ndarray) -> float:
    known = np.isfinite(height)
    assert known.sum() > 500
    return float(np.median(np.abs(height[known] - truth[known])))


def test_a_sweep_with_point_times_maps_the_terrain_as_if_taken_at_once():
    height, truth, counters = mapped(None)
    assert counters.get("clouds_deskewed") == 1
    straight = _error_m(height, truth)
    smeared_height, _, off = mapped(False)
    assert off.get("clouds_deskewed") == 0
    smeared = _error_m(smeared_height, truth)
    print(f"median height error: deskewed {straight * 100:.1f} cm, as stamped {smeared * 100:.1f} cm")
    assert straight < 0.5 * smeared
    assert straight == pytest.approx(0.0, abs=0.03)
