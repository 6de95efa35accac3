"""Pose interpolation, transforms and the pose buffer."""

import math

import numpy as np
import pytest

from slopemap.core.pose import Pose, PoseBuffer, compose, interpolate, slerp, transform_points, yaw_quaternion


def test_interpolation_is_linear_in_position_and_slerp_in_orientation():
    p0 = Pose(0, (0.0, 0.0, 0.0), yaw_quaternion(0.0))
    p1 = Pose(100, (10.0, -4.0, 2.0), yaw_quaternion(math.radians(90)))
    mid = interpolate(p0, p1, 25)
    assert mid.position == pytest.approx((2.5, -1.0, 0.5))
    assert mid.yaw_rad == pytest.approx(math.radians(22.5))
    assert mid.stamp_ns == 25


def test_slerp_takes_the_short_way_round():
    q0 = yaw_quaternion(math.radians(170))
    q1 = yaw_quaternion(math.radians(-170))
    q = slerp(q0, q1, 0.5)
    yaw = Pose(0, (0, 0, 0), q).yaw_rad
    assert abs(abs(math.degrees(yaw)) - 180.0) < 1e-6


def test_transform_points_rotates_then_translates():
    pose = Pose(0, (1.0, 2.0, 3.0), yaw_quaternion(math.radians(90)))
    out = transform_points(np.array([[1.0, 0.0, 0.0]]), pose)
    np.testing.assert_allclose(out, [[1.0, 3.0, 3.0]], atol=1e-12)
    sensor = Pose(0, (0.5, 0.0, 1.0), (0.0, 0.0, 0.0, 1.0))
    chained = compose(pose, sensor)
    np.testing.assert_allclose(transform_points(np.zeros((1, 3)), chained), [[1.0, 2.5, 4.0]], atol=1e-12)


def test_buffer_interpolates_inside_and_refuses_beyond_the_tolerance():
    buf = PoseBuffer(capacity=10, tolerance_ns=50)
    for t in (300, 100, 200):  # out of order on purpose
        buf.add(Pose(t, (float(t), 0.0, 0.0)))
    assert buf.lookup(150).position[0] == pytest.approx(150.0)
    assert buf.lookup(340).position[0] == 300.0  # close enough to the newest
    assert buf.lookup(351) is None
    assert buf.lookup(49) is None
    assert buf.latest.stamp_ns == 300


def test_buffer_refuses_to_bridge_a_long_gap_and_drops_the_oldest():
    # Two poses: no period observed, so the max gap is twice the tolerance.
    buf = PoseBuffer(capacity=3, tolerance_ns=10)
    buf.add(Pose(0, (0.0, 0.0, 0.0)))
    buf.add(Pose(1000, (1.0, 0.0, 0.0)))
    assert buf.lookup(500) is None
    assert buf.lookup(995).position[0] == 1.0
    for t in (1010, 1020, 1030):
        buf.add(Pose(t, (0.0, 0.0, 0.0)))
    assert len(buf) == 3 and buf.lookup(0) is None


def test_brackets_says_when_lookup_interpolates():
    buf = PoseBuffer(capacity=10, tolerance_ns=50)
    assert not buf.brackets(0)
    buf.add(Pose(100, (0.0, 0.0, 0.0)))
    assert buf.brackets(100) and not buf.brackets(120)  # 120 is only "close to the newest"
    buf.add(Pose(200, (1.0, 0.0, 0.0)))
    assert buf.brackets(150) and not buf.brackets(99) and not buf.brackets(201)
    buf.add(Pose(400, (3.0, 0.0, 0.0)))  # wider than twice the tolerance, and no period observed yet
    assert not buf.brackets(300)


def test_the_observed_period_is_the_median_gap_once_three_gaps_are_buffered():
    buf = PoseBuffer(capacity=50, tolerance_ns=50)
    for t in (0, 200, 400):
        buf.add(Pose(t, (0.0, 0.0, 0.0)))
    assert buf.period_ns is None  # two gaps: one odd gap could be the median
    buf.add(Pose(600, (0.0, 0.0, 0.0)))
    assert buf.period_ns == 200
    buf.add(Pose(1600, (0.0, 0.0, 0.0)))  # a dropout does not lengthen it
    assert buf.period_ns == 200


def test_the_derived_max_gap_is_three_periods_but_never_below_twice_the_tolerance():
    slow = PoseBuffer(capacity=50, tolerance_ns=50)
    for t in range(0, 2001, 500):
        slow.add(Pose(t, (float(t), 0.0, 0.0)))
    assert slow.max_gap_ns == 1500
    assert slow.brackets(1250) and slow.lookup(1250).position[0] == pytest.approx(1250.0)
    fast = PoseBuffer(capacity=50, tolerance_ns=50)
    for t in (0, 10, 20, 30, 230):
        fast.add(Pose(t, (float(t), 0.0, 0.0)))
    assert fast.max_gap_ns == 100  # 3 x 10 is less than 2 x 50
    assert not fast.brackets(130) and fast.lookup(130) is None


def test_an_explicit_max_gap_replaces_the_derived_one():
    buf = PoseBuffer(capacity=50, tolerance_ns=50, max_gap_ns=1000)
    for t in (0, 10, 20, 30, 930):
        buf.add(Pose(t, (float(t), 0.0, 0.0)))
    assert buf.max_gap_ns == 1000
    assert buf.lookup(480).position[0] == pytest.approx(480.0)
    with pytest.raises(ValueError, match="max_gap_ns"):
        PoseBuffer(max_gap_ns=-1)
