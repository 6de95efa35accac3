"""Accuracy against analytic terrain: a 64-ring LiDAR over planes of 0 to 30 degrees.

Truth is known exactly: slope = the plane's, ascent azimuth = the plane's azimuth.
"""

import math

import numpy as np
import pytest

from slopemap.core import layers
from slopemap.core.mapper import SlopeMapper
from slopemap.core.pose import Pose
from slopemap_lab.sim.lidar import LidarOptions, scan
from slopemap_lab.sim.scenes import plane

LIDAR = LidarOptions(rings=64, azimuth_step_deg=0.4, range_noise_m=0.0, max_range_m=40.0)


def _map_plane(slope_deg: float, azimuth_deg: float, scans: int = 20):
    scene = plane(slope_deg, azimuth_deg)
    mapper = SlopeMapper()
    rng = np.random.default_rng(int(slope_deg * 100 + azimuth_deg))
    snap = None
    for i in range(scans):
        x = 0.25 * i  # a slow drive along +x, so the rings sweep new cells and the window moves
        pose = Pose(i * 100_000_000, (x, 0.0, float(scene.ground(np.array(x), np.array(0.0)))))
        s = scan(scene, pose, LIDAR, rng)
        # 2 cm height noise on every return, as the issue specifies.
        xyz = s.xyz.copy()
        xyz[:, 2] += rng.normal(0.0, 0.02, len(xyz)).astype(np.float32)
        snap = mapper.update(xyz, None, pose)
    return snap


def _within(snap, radius_m):
    xc, yc = snap.cell_centres()
    vx, vy = snap.vehicle.position[:2]
    return np.hypot(xc - vx, yc - vy) <= radius_m


@pytest.mark.parametrize("slope_deg, azimuth_deg", [(0.0, 0.0), (5.0, 30.0), (10.0, 135.0), (16.7, -90.0),
                                                    (20.0, 180.0), (30.0, -45.0)])
def test_slope_rmse_and_direction_error_after_twenty_scans(slope_deg, azimuth_deg):
    snap = _map_plane(slope_deg, azimuth_deg)
    near = _within(snap, 20.0)
    slope = snap.layers[layers.SLOPE]
    known = near & np.isfinite(slope)
    assert known.sum() > 0.3 * near.sum()  # most of the disc is mapped
    rmse = math.sqrt(np.mean((np.degrees(slope[known]) - slope_deg) ** 2))
    assert rmse <= 0.5, f"slope RMSE {rmse:.3f} deg"
    if slope_deg >= 5.0:
        direction = snap.layers[layers.SLOPE_DIR][known]
        err = np.degrees(np.abs(np.angle(np.exp(1j * (direction - math.radians(azimuth_deg))))))
        assert math.sqrt(np.mean(err**2)) <= 2.0, f"direction RMS error {math.sqrt(np.mean(err**2)):.2f} deg"
    # Steeper than the threshold is lethal everywhere it is known; gentler is free.
    cost = snap.layers[layers.COST][known]
    if slope_deg > 17.5:
        assert (cost == layers.COST_LETHAL).mean() > 0.95
    elif slope_deg < 15.0:
        assert (cost == layers.COST_FREE).all()


def test_the_papers_fusion_stays_available_and_maps_a_plane():
    import dataclasses

    from slopemap.core.params import CoreParams

    params = CoreParams()
    params = dataclasses.replace(params, fusion=dataclasses.replace(params.fusion, slope_fusion="paper"))
    scene = plane(12.0, 60.0)
    mapper = SlopeMapper(params)
    rng = np.random.default_rng(5)
    for i in range(5):
        pose = Pose(i, (0.0, 0.0, 0.0))
        snap = mapper.update(scan(scene, pose, LIDAR, rng).xyz, None, pose)
    near = _within(snap, 15.0) & np.isfinite(snap.layers[layers.SLOPE])
    assert near.sum() > 1000
    assert np.degrees(np.abs(snap.layers[layers.SLOPE][near] - math.radians(12.0))).mean() < 0.5
    direction_err = np.angle(np.exp(1j * (snap.layers[layers.SLOPE_DIR][near] - math.radians(60.0))))
    assert np.degrees(np.abs(direction_err)).mean() < 2.0
    assert "slope" in mapper.state.arrays and "grad_x" not in mapper.state.arrays
