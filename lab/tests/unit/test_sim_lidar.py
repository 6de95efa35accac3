"""The LiDAR: ring geometry on a plane, occlusion, roughness, frames."""

import math

import numpy as np
import pytest

from slopemap.core.pose import Pose, transform_points, yaw_quaternion
from slopemap_lab.sim.lidar import LidarOptions, scan, sensor_pose, to_frame
from slopemap_lab.sim.scenes import Scene, plane, smoothstep

SMALL = LidarOptions(rings=16, fov_min_deg=-25.0, fov_max_deg=3.0, azimuth_step_deg=2.0)


def _flat(canopy=None, leak=1.0, ground=None):
    zero = lambda x, y: np.zeros(np.broadcast_shapes(np.shape(x), np.shape(y)))  # noqa: E731
    return Scene("test", ground or zero, canopy or zero, ((-1.0, 0.0), (1.0, 0.0)), leak=leak,
                 half_extent_m=30.0)


def test_flat_plane_points_lie_on_the_ground_at_the_ring_ranges():
    opts = SMALL
    s = scan(_flat(), Pose(0, (0.5, -0.3, 0.0)), opts, np.random.default_rng(3))
    assert s.xyz.dtype == np.float32 and s.xyz.shape == (len(s), 3)
    sigma = opts.range_noise_m
    # Range noise is along the ray, so height noise is at most sigma * sin(elevation).
    assert np.max(np.abs(s.xyz[:, 2])) < 5 * sigma
    elev = opts.elevations_rad[s.ring]
    assert np.all(elev < 0)  # rings at or above the horizon never meet the plane
    h = opts.mount_height_m
    np.testing.assert_allclose(s.range_m, h / np.sin(-elev), atol=5 * sigma)
    horiz = np.hypot(s.xyz[:, 0] - 0.5, s.xyz[:, 1] + 0.3)
    np.testing.assert_allclose(horiz, h / np.tan(-elev), atol=5 * sigma)


def test_point_count_follows_the_options():
    opts = SMALL
    s = scan(_flat(), Pose(0, (0.0, 0.0, 0.0)), opts)
    elev = opts.elevations_rad
    ring_range = opts.mount_height_m / np.sin(-elev[elev < 0])
    visible = int(np.sum((ring_range >= opts.min_range_m) & (ring_range * np.cos(elev[elev < 0]) < 29.0)))
    assert len(s) == visible * len(opts.azimuths_rad) <= opts.rays
    short = LidarOptions(rings=16, azimuth_step_deg=2.0, max_range_m=10.0)
    assert len(scan(_flat(), Pose(0, (0.0, 0.0, 0.0)), short)) < len(s)
    assert np.max(scan(_flat(), Pose(0, (0.0, 0.0, 0.0)), short).range_m) <= 10.0
    dropped = scan(_flat(), Pose(0, (0.0, 0.0, 0.0)), LidarOptions(rings=16, azimuth_step_deg=2.0,
                                                                    dropout=0.5))
    assert 0.35 * len(s) < len(dropped) < 0.65 * len(s)


def test_a_wall_hides_the_ground_behind_it():
    def wall(x, y):
        return 3.0 * smoothstep(x - 8.0, 0.3) * (1 - smoothstep(x - 10.0, 0.3)) * np.ones_like(y)

    opts = LidarOptions(rings=32, azimuth_step_deg=1.0)
    open_ground = scan(_flat(), Pose(0, (0.0, 0.0, 0.0)), opts)
    walled = scan(_flat(ground=wall), Pose(0, (0.0, 0.0, 0.0)), opts)
    behind = lambda s: (s.xyz[:, 0] > 10.5) & (np.abs(s.xyz[:, 2]) < 0.1)  # noqa: E731
    assert behind(open_ground).sum() > 500
    assert behind(walled).sum() == 0  # the 3 m wall is above the 2 m sensor: nothing behind it
    face = (walled.xyz[:, 0] > 7.9) & (walled.xyz[:, 0] < 8.6) & (walled.xyz[:, 2] > 0.2)
    assert face.sum() > 100  # the wall's face is what the rays hit instead


def test_dense_vegetation_leaks_into_the_ground_cloud_and_sparse_does_not():
    def canopy(x, y):
        return np.where(np.abs(np.asarray(x) + 0 * y) < 100, 0.6, 0.0)

    dense = scan(_flat(canopy=canopy, leak=1.0), Pose(0, (0.0, 0.0, 0.0)), SMALL)
    sparse = scan(_flat(canopy=canopy, leak=0.0), Pose(0, (0.0, 0.0, 0.0)), SMALL)
    assert abs(float(np.median(dense.xyz[:, 2])) - 0.6) < 0.02
    assert abs(float(np.median(sparse.xyz[:, 2]))) < 0.02


def test_roughness_grows_with_canopy_height():
    def canopy(x, y):
        return np.clip(0.05 * (np.asarray(x) + 20.0), 0.0, 2.0) + 0 * y  # 0 at x = -20, 1 m at x = 0

    s = scan(_flat(canopy=canopy, leak=0.0), Pose(0, (0.0, 0.0, 0.0)), LidarOptions(rings=32, azimuth_step_deg=1.0))
    assert s.roughness.dtype == np.float32
    assert s.roughness.min() >= 0.0 and s.roughness.max() <= 1.0
    c = canopy(s.xyz[:, 0].astype(float), 0.0)
    bins = np.digitize(c, [0.2, 0.4, 0.6, 0.8])
    means = [float(s.roughness[bins == b].mean()) for b in range(5)]
    assert all(b > a for a, b in zip(means, means[1:]))
    saturated = c >= 1.0
    assert np.all(s.roughness[saturated] == 1.0)
    bare = scan(_flat(), Pose(0, (0.0, 0.0, 0.0)), SMALL)
    assert bare.roughness.mean() < 0.05 and bare.roughness.max() < 0.15


def test_slanted_plane_points_on_the_surface():
    scene = plane(12.0, 30.0, half_extent_m=30.0)
    s = scan(scene, Pose(0, (2.0, 1.0, float(scene.ground(np.array(2.0), np.array(1.0))))), SMALL)
    resid = s.xyz[:, 2] - scene.ground(s.xyz[:, 0].astype(float), s.xyz[:, 1].astype(float))
    assert np.max(np.abs(resid)) < 0.15
    assert abs(float(np.mean(resid))) < 0.01


def test_to_frame_inverts_transform_points_and_sensor_sits_on_the_vehicle_z_axis():
    pitch = math.radians(10.0)
    q_pitch = (0.0, math.sin(pitch / 2), 0.0, math.cos(pitch / 2))
    from slopemap.core.pose import quaternion_multiply
    q = quaternion_multiply(yaw_quaternion(0.7), q_pitch)
    pose = Pose(5, (3.0, -2.0, 1.0), q)
    pts = np.random.default_rng(0).normal(size=(50, 3)) * 10
    np.testing.assert_allclose(to_frame(transform_points(pts, pose), pose), pts, atol=1e-9)
    sp = sensor_pose(pose, 2.0)
    np.testing.assert_allclose(to_frame(np.array([sp.position]), pose), [[0.0, 0.0, 2.0]], atol=1e-12)
    assert sp.position[2] < 3.0  # tilted mount: below the vertical


def test_options_are_validated_by_name():
    with pytest.raises(ValueError, match="rings"):
        LidarOptions(rings=0)
    with pytest.raises(ValueError, match="min_range_m"):
        LidarOptions(min_range_m=60.0)


def test_a_tilted_mounts_ground_points_rotated_back_by_the_extrinsic_lie_on_the_ground():
    from slopemap.core.pose import compose

    opts = LidarOptions(rings=16, azimuth_step_deg=4.0, mount_pitch_deg=19.0, mount_roll_deg=3.0,
                        mount_height_m=0.8, range_noise_m=0.0)
    scene = plane(8.0, 40.0, half_extent_m=30.0)
    vehicle = Pose(0, (2.0, 1.0, float(scene.ground(np.array(2.0), np.array(1.0)))), yaw_quaternion(0.4))
    s = scan(scene, vehicle, opts)
    placed = transform_points(s.xyz_sensor, compose(vehicle, opts.extrinsic))
    resid = placed[:, 2] - scene.ground(placed[:, 0], placed[:, 1])
    assert len(s) > 500 and np.max(np.abs(resid)) < 0.02
    np.testing.assert_allclose(placed, s.xyz, atol=1e-3)
    # The same points read as from a level sensor miss the ground by metres: the tilt matters.
    level = transform_points(s.xyz_sensor, compose(vehicle, LidarOptions(mount_height_m=0.8).extrinsic))
    assert np.max(np.abs(level[:, 2] - scene.ground(level[:, 0], level[:, 1]))) > 1.0


def test_a_sensor_pitched_down_sees_the_ground_nearer_ahead_than_behind():
    opts = LidarOptions(rings=16, azimuth_step_deg=4.0, mount_pitch_deg=19.0)
    s = scan(_flat(), Pose(0, (0.0, 0.0, 0.0)), opts)
    ahead, behind = s.xyz[s.xyz[:, 0] > 0.5, 0], -s.xyz[s.xyz[:, 0] < -0.5, 0]
    assert np.median(ahead) < 0.5 * np.median(behind)
    e = opts.extrinsic
    assert e.position == (0.0, 0.0, opts.mount_height_m)
    assert opts.extrinsic_config()["rotation"] == pytest.approx(list(e.orientation))
    forward = e.rotation_matrix()[:, 0]
    assert math.degrees(math.asin(-forward[2])) == pytest.approx(19.0)  # forward axis down
    np.testing.assert_allclose(sensor_pose(Pose(0, (1.0, 2.0, 3.0)), opts).position, (1.0, 2.0, 5.0))


def test_a_level_extrinsic_is_the_mount_height_and_sensor_pose_takes_either_form():
    opts = LidarOptions(mount_height_m=1.5)
    assert opts.extrinsic == Pose(0, (0.0, 0.0, 1.5), (0.0, 0.0, 0.0, 1.0))
    vehicle = Pose(7, (1.0, 2.0, 3.0), yaw_quaternion(0.3))
    assert sensor_pose(vehicle, opts) == sensor_pose(vehicle, 1.5)
    with pytest.raises(ValueError, match="mount_pitch_deg"):
        LidarOptions(mount_pitch_deg=95.0)
    with pytest.raises(ValueError, match="sweep_s"):
        LidarOptions(sweep_s=-0.1)
    with pytest.raises(ValueError, match="wild_cloud_fraction"):
        LidarOptions(wild_cloud_fraction=1.5)


SWEEP = LidarOptions(rings=16, azimuth_step_deg=4.0, sweep_s=0.1, range_noise_m=0.0)


def test_per_point_times_increase_with_azimuth_within_the_sweep():
    s = scan(_flat(), Pose(0, (0.0, 0.0, 0.0)), SWEEP)
    n = len(SWEEP.azimuths_rad)
    np.testing.assert_array_equal(s.time_offset_ns, np.rint(s.column / n * 0.1e9).astype(np.int64))
    assert s.time_offset_ns.min() == 0 and s.time_offset_ns.max() < 0.1e9
    order = np.argsort(s.column, kind="stable")
    assert np.all(np.diff(s.time_offset_ns[order]) >= 0)
    assert np.all(scan(_flat(), Pose(0, (0.0, 0.0, 0.0)), SMALL).time_offset_ns == 0)


@pytest.mark.parametrize("speed_mps, turn_dps", [(3.0, 0.0), (0.0, 30.0), (3.0, 30.0)])
def test_points_read_with_the_start_pose_are_smeared_by_the_motion_and_with_their_own_are_not(speed_mps, turn_dps):
    from slopemap.core.pose import compose
    from slopemap_lab.sim.lidar import points_to_map

    w = math.radians(turn_dps)

    def pose_at(stamp_ns):
        t = stamp_ns * 1e-9
        return Pose(stamp_ns, (speed_mps * t, 0.0, 0.0), yaw_quaternion(w * t))

    s = scan(_flat(), pose_at(0), SWEEP, pose_at=pose_at)
    t = s.time_offset_ns * 1e-9
    own = points_to_map(s.xyz_sensor, s.time_offset_ns, 0, pose_at, SWEEP.extrinsic)
    assert np.max(np.linalg.norm(own - s.xyz, axis=1)) < 1e-3
    assert np.max(np.abs(own[:, 2])) < 1e-3  # every point on the ground where it was fired
    start = transform_points(s.xyz_sensor, compose(pose_at(0), SWEEP.extrinsic))
    late = t > 0.09
    if turn_dps == 0.0:  # pure translation: each point lags by the distance driven since the stamp
        np.testing.assert_allclose(np.linalg.norm(own - start, axis=1), speed_mps * t, atol=1e-3)
        assert np.max(np.linalg.norm(own - start, axis=1)[late]) == pytest.approx(0.3, abs=0.01)
    if speed_mps == 0.0:  # pure rotation: each point's bearing lags by the turn since the stamp
        lag = np.arctan2(own[:, 1], own[:, 0]) - np.arctan2(start[:, 1], start[:, 0])
        lag = (lag + np.pi) % (2 * np.pi) - np.pi
        np.testing.assert_allclose(np.degrees(lag), turn_dps * t, atol=1e-3)
        assert np.degrees(lag[late]).max() == pytest.approx(3.0, abs=0.1)
    assert np.median(np.linalg.norm(own - start, axis=1)[late]) > 0.25


def test_a_wild_cloud_carries_the_three_sorts_of_wild_points_and_a_tame_one_none():
    from slopemap_lab.sim.lidar import WILD

    opts = LidarOptions(rings=16, azimuth_step_deg=4.0, wild_points_per_cloud=6)
    scene = plane(5.0, 0.0, half_extent_m=30.0)
    s = scan(scene, Pose(0, (0.0, 0.0, 0.0)), opts, np.random.default_rng(5), wild=True)
    wild = s.kind == WILD
    assert wild.sum() == 6
    z = s.xyz_sensor[wild, 2]
    assert (z == 1e6).sum() == 2
    assert (np.abs(np.linalg.norm(s.xyz_sensor[wild], axis=1) - 1e4) < 1.0).sum() == 2
    below = s.xyz[wild, 2] - scene.ground(s.xyz[wild, 0].astype(float), s.xyz[wild, 1].astype(float))
    multipath = below[np.abs(below) < 100]
    assert len(multipath) == 2 and np.all((multipath < -0.5) & (multipath > -6.0))
    np.testing.assert_allclose(s.range_m[wild], np.linalg.norm(s.xyz_sensor[wild], axis=1), rtol=1e-6)
    assert not (scan(scene, Pose(0, (0.0, 0.0, 0.0)), opts, wild=False).kind == WILD).any()
