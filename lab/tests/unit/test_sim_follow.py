"""The simulated vehicle that follows a planner's path: along a line at its speed cap, turning in
place at a sharp corner, refusing a move it is told not to make, stopping at the path's end, and
feeling the ground's roll and pitch."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slopemap_lab.sim.follow import FollowerParams, PathFollower, track_length_m
from slopemap_lab.sim.scenes import Scene, get_scene

DT = 0.02


def _flat():
    return get_scene("plane")


def _drive(f, seconds, may_enter=None):
    for _ in range(int(round(seconds / DT))):
        f.step(DT, may_enter)


def test_a_straight_path_is_followed_at_the_speed_cap_and_the_vehicle_stops_at_its_end():
    f = PathFollower(_flat(), (0.0, 0.0), 0.0, FollowerParams(max_speed_mps=3.0))
    f.set_path(np.array([[0.0, 0.0], [10.0, 0.0]]), np.array([2.0, 2.0]))
    _drive(f, 2.0)
    assert f.x == pytest.approx(4.0, abs=0.05) and abs(f.y) < 1e-9
    _drive(f, 5.0)
    assert f.x == pytest.approx(10.0, abs=1e-6) and f.speed_mps == 0.0
    assert track_length_m(f.track) == pytest.approx(10.0, abs=1e-6)


def test_the_vehicle_brakes_before_a_slow_stretch_not_on_it():
    f = PathFollower(_flat(), (0.0, 0.0), 0.0, FollowerParams(max_speed_mps=3.0, brake_ahead_m=2.0))
    path = np.array([[0.0, 0.0], [4.0, 0.0], [5.0, 0.0], [20.0, 0.0]])
    f.set_path(path, np.array([3.0, 3.0, 0.5, 0.5]))
    while f.x < 2.0:
        f.step(DT)
    assert f.speed_mps == pytest.approx(3.0)
    while f.x < 3.1:
        f.step(DT)
    assert f.speed_mps == pytest.approx(0.5)  # within brake_ahead_m of the slow waypoint


def test_a_sharp_corner_is_turned_in_place():
    f = PathFollower(_flat(), (0.0, 0.0), 0.0, FollowerParams(max_yaw_rate_deg_s=90.0, turn_in_place_deg=30.0))
    f.set_path(np.array([[0.0, 0.0], [0.0, 5.0]]))  # straight to the left of the vehicle
    f.step(DT)
    assert f.speed_mps == 0.0 and f.yaw == pytest.approx(math.radians(90.0 * DT))
    _drive(f, 3.0)
    assert f.x == pytest.approx(0.0, abs=0.05) and f.y > 2.0


def test_a_refused_move_leaves_the_vehicle_where_it_is():
    f = PathFollower(_flat(), (0.0, 0.0), 0.0)
    f.set_path(np.array([[0.0, 0.0], [10.0, 0.0]]))
    _drive(f, 2.0, may_enter=lambda x, y: x < 1.0)
    assert f.x < 1.0 and f.speed_mps == 0.0


def test_without_a_path_the_vehicle_stands():
    f = PathFollower(_flat(), (1.0, 2.0), 0.5)
    f.set_path(np.array([[1.0, 2.0], [5.0, 2.0]]))
    f.stop()
    _drive(f, 1.0)
    assert (f.x, f.y) == (1.0, 2.0) and len(f.track) == 51


def test_across_a_side_slope_the_vehicle_rolls_and_along_it_it_pitches():
    tilt = math.tan(math.radians(10.0))
    scene = Scene("tilt", lambda x, y: tilt * y + 0.0 * x, lambda x, y: 0.0 * (x + y), ((0.0, 0.0), (1.0, 0.0)))
    across = PathFollower(scene, (0.0, 0.0), 0.0)  # heading +x, the ground rises to its left
    assert math.degrees(across.track[-1].roll_rad) == pytest.approx(10.0, abs=1e-6)
    assert across.track[-1].pitch_rad == pytest.approx(0.0, abs=1e-9)
    up = PathFollower(scene, (0.0, 0.0), math.pi / 2)  # heading +y, uphill: nose up is pitch < 0
    assert math.degrees(up.track[-1].pitch_rad) == pytest.approx(-10.0, abs=1e-6)


def test_speed_caps_must_match_the_waypoints_and_bad_params_name_the_field():
    f = PathFollower(_flat(), (0.0, 0.0), 0.0)
    with pytest.raises(ValueError, match="one value per waypoint"):
        f.set_path(np.zeros((3, 2)), np.ones(2))
    with pytest.raises(ValueError, match="lookahead_m"):
        FollowerParams(lookahead_m=0.0)
