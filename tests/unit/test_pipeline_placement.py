"""A cloud's frame and its points in the map frame, on hand-made frames, poses and points."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slopemap.core.pose import Pose, yaw_quaternion
from slopemap.pipeline.errors import Rejected
from slopemap.pipeline.placement import CloudFrame, CloudPoints, Frames, cloud_frame, to_map
from slopemap.pipeline.sources import CloudInput

LIDAR = Pose(0, (1.0, 0.0, 2.0), yaw_quaternion(math.pi))  # 1 m ahead, 2 m up, facing back
FRAMES = Frames("odom", "base_link", {"lidar": LIDAR})
VEHICLE = Pose(0, (10.0, 5.0, 0.0), yaw_quaternion(math.pi / 2))  # facing +y
POINT = CloudPoints(np.array([[1.0, 0.0, 0.0]]))


def test_a_cloud_in_the_map_frame_is_read_as_a_map_frame_cloud():
    assert cloud_frame("odom", None, FRAMES) == CloudFrame("odom", None, "map")


def test_a_cloud_in_the_vehicle_frame_is_read_as_a_vehicle_frame_cloud():
    assert cloud_frame("base_link", None, FRAMES) == CloudFrame("base_link", None, "vehicle")


def test_a_cloud_in_a_frame_with_an_extrinsic_is_a_sensor_frame_cloud():
    assert cloud_frame("lidar", None, FRAMES) == CloudFrame("lidar", LIDAR, "sensor")


def test_the_sources_frame_overrides_the_clouds_own():
    source = CloudInput("front", "robot/front", frame="lidar")
    assert cloud_frame("whatever", source, FRAMES) == CloudFrame("lidar", LIDAR, "sensor")


def test_the_sources_extrinsic_overrides_the_configured_one():
    own = Pose(0, (0.0, 0.0, 1.0))
    source = CloudInput("front", "robot/front", extrinsic=own)
    assert cloud_frame("lidar", source, FRAMES).extrinsic == own


def test_a_cloud_in_a_frame_without_an_extrinsic_is_refused_as_unknown_frame():
    with pytest.raises(Rejected, match="cloud frame_id 'map' is neither the map frame 'odom'") as info:
        cloud_frame("map", None, FRAMES)
    assert info.value.reason == "unknown_frame"


def test_map_frame_points_are_used_as_they_are():
    placed = to_map(POINT, CloudFrame("odom", None, "map"), VEHICLE)
    np.testing.assert_array_equal(placed.points.xyz_m, POINT.xyz_m)
    assert placed.sensor_xy_m is None


def test_vehicle_frame_points_are_moved_by_the_vehicle_pose():
    placed = to_map(POINT, CloudFrame("base_link", None, "vehicle"), VEHICLE)
    np.testing.assert_allclose(placed.points.xyz_m, [[10.0, 6.0, 0.0]], atol=1e-12)
    assert placed.sensor_xy_m is None


def test_sensor_frame_points_are_moved_by_the_vehicle_and_extrinsic_and_say_where_the_sensor_is():
    placed = to_map(POINT, CloudFrame("lidar", LIDAR, "sensor"), VEHICLE)
    np.testing.assert_allclose(placed.points.xyz_m, [[10.0, 5.0, 2.0]], atol=1e-12)
    assert placed.sensor_xy_m == pytest.approx((10.0, 6.0))


def test_a_sensor_frame_clouds_obstacles_move_with_it_and_its_roughness_is_kept():
    points = CloudPoints(POINT.xyz_m, np.array([0.5], np.float32), np.array([[2.0, 0.0, 0.0]]))
    placed = to_map(points, CloudFrame("lidar", LIDAR, "sensor"), VEHICLE)
    np.testing.assert_allclose(placed.points.obstacle_xyz_m, [[10.0, 4.0, 2.0]], atol=1e-12)
    assert placed.points.roughness is points.roughness
