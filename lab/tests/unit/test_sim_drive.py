"""The vehicle: timing of frames and poses, poses on the ground, attitude from the terrain."""

import math

import numpy as np
import pytest

from slopemap_lab.sim.drive import Drive, PoseNoise, drive
from slopemap_lab.sim.lidar import LidarOptions
from slopemap_lab.sim.scenes import plane

SMALL = LidarOptions(rings=8, azimuth_step_deg=4.0)


def test_frames_at_the_lidar_rate_along_the_path():
    scene = plane(0.0, 0.0, half_extent_m=20.0)
    frames = list(drive(scene, seconds=0.5, speed_mps=2.0, lidar=SMALL, start_ns=1_000))
    assert [f.stamp_ns for f in frames] == [1_000 + k * 100_000_000 for k in range(6)]
    xs = [f.pose.position[0] for f in frames]
    np.testing.assert_allclose(np.diff(xs), 0.2, atol=1e-9)
    assert frames[0].pose.position[:2] == pytest.approx(scene.path[0])
    f = frames[-1]
    assert f.xyz.dtype == np.float32 and f.roughness.shape == (len(f.xyz),)
    assert abs(f.pose.yaw_rad) < 1e-9


def test_vehicle_stops_at_the_end_and_turns_at_corners():
    scene = plane(0.0, 0.0, half_extent_m=20.0)
    import dataclasses
    scene = dataclasses.replace(scene, path=((0.0, 0.0), (10.0, 0.0), (10.0, 10.0)))
    d = Drive(scene, speed_mps=5.0, lidar=SMALL)
    assert d.duration_s == pytest.approx(4.0)
    end = d.true_pose(10 * 10**9)
    assert end.position[:2] == pytest.approx((10.0, 10.0))
    assert d.true_pose(1 * 10**9).yaw_rad == pytest.approx(0.0, abs=1e-9)
    assert d.true_pose(3 * 10**9).yaw_rad == pytest.approx(math.pi / 2, abs=1e-9)
    assert 0.1 < d.true_pose(2 * 10**9).yaw_rad < math.pi / 2 - 0.1  # smooth at the corner


def test_pose_follows_the_terrain():
    scene = plane(10.0, 0.0, half_extent_m=20.0)  # uphill along +x, the driving direction
    d = Drive(scene, lidar=SMALL)
    p = d.true_pose(2 * 10**9)
    x, y, z = p.position
    assert z == pytest.approx(float(scene.ground(np.array(x), np.array(y))))
    forward = p.rotation_matrix()[:, 0]
    assert math.degrees(math.asin(forward[2])) == pytest.approx(10.0, abs=1e-6)  # nose up
    level = Drive(scene, lidar=SMALL, follow_terrain=False).true_pose(2 * 10**9)
    assert level.rotation_matrix()[2, 0] == pytest.approx(0.0, abs=1e-12)
    side = Drive(plane(8.0, 90.0, half_extent_m=20.0), lidar=SMALL).true_pose(10**9)
    left = side.rotation_matrix()[:, 1]
    assert math.degrees(math.asin(left[2])) == pytest.approx(8.0, abs=0.05)  # left side up


def test_pose_stream_and_noise():
    scene = plane(0.0, 0.0, half_extent_m=20.0)
    d = Drive(scene, lidar=SMALL)
    poses = d.poses(0, 10**9, rate_hz=50.0)
    assert len(poses) == 51 and poses[1].stamp_ns == 20_000_000
    noisy = Drive(scene, lidar=SMALL, pose_noise=PoseNoise(position_m=0.1, yaw_deg=1.0), seed=4)
    a = noisy.reported_pose(10**9)
    assert a.position != d.true_pose(10**9).position
    assert noisy.reported_pose(10**9) == a  # reproducible per stamp
    errs = [np.hypot(*(np.subtract(noisy.reported_pose(t).position, d.true_pose(t).position)[:2]))
            for t in range(0, 10**9, 10**7)]
    assert 0.05 < float(np.mean(errs)) < 0.2
