"""Deskewing a sweep: points measured from a moving sensor, moved into its frame at the stamp."""

from __future__ import annotations

import numpy as np
import pytest

from slopemap.core.deskew import MAX_SLICES, deskew, slice_times


def _rot_z(deg: float) -> np.ndarray:
    r = np.radians(deg)
    return np.array([[np.cos(r), -np.sin(r), 0.0], [np.sin(r), np.cos(r), 0.0], [0.0, 0.0, 1.0]])


def test_slices_cut_the_sweep_into_equal_times_and_leave_unknown_times_out():
    t = np.array([0.0, 0.0049, 0.005, 0.0099, 0.01, np.nan], np.float32)
    slice_of, middles = slice_times(t, 0.005)
    assert slice_of.tolist() == [0, 0, 1, 1, 1, -1]
    np.testing.assert_allclose(middles, [0.0025, 0.0075], atol=1e-6)


def test_a_long_sweep_gets_at_most_the_slice_budget_and_no_time_none():
    slice_of, middles = slice_times(np.linspace(0, 10.0, 1000, dtype=np.float32), 0.005)
    assert len(middles) == MAX_SLICES and slice_of.max() == MAX_SLICES - 1
    assert slice_times(np.full(3, np.nan, np.float32)) is None
    with pytest.raises(ValueError, match="slice_s must be > 0 s"):
        slice_times(np.zeros(3, np.float32), 0.0)


def test_a_sweep_from_a_moving_turning_sensor_comes_back_to_the_world_points():
    # The sensor at the stamp is the reference; at time t it has moved 3 m/s along x and turned 30 deg/s.
    rng = np.random.default_rng(2)
    world = rng.uniform(-20, 20, (2000, 3))  # in the reference frame
    t = np.sort(rng.uniform(0.0, 0.1, len(world)))
    slice_of, middles = slice_times(t.astype(np.float32), 0.005)
    rotations = np.stack([_rot_z(30.0 * m) for m in middles])
    translations = np.stack([[3.0 * m, 0.0, 0.0] for m in middles])
    # What the sensor measured: each point in the sensor's frame at the point's own time.
    measured = np.stack([_rot_z(30.0 * ti).T @ (p - [3.0 * ti, 0.0, 0.0]) for p, ti in zip(world, t)])
    skewed_m = np.linalg.norm(measured - world, axis=1).max()
    got = deskew(measured, slice_of, rotations, translations)
    # Within half a slice of motion, 2.5 ms: 7.5 mm at 3 m/s, and 0.075 deg at 30 deg/s over the
    # points' reach of up to 35 m (4.6 cm).
    reach_m = np.linalg.norm(world, axis=1)
    bound = 0.0075 + reach_m * np.radians(0.075)
    assert (np.linalg.norm(got - world, axis=1) <= bound + 1e-6).all()
    assert skewed_m > 1.0


def test_points_without_a_time_and_the_dtype_are_kept():
    xyz = np.ones((3, 3), np.float32)
    got = deskew(xyz, np.array([0, -1, 0]), np.stack([_rot_z(90.0)]), np.zeros((1, 3)))
    assert got.dtype == np.float32
    np.testing.assert_allclose(got[1], xyz[1])
    np.testing.assert_allclose(got[0], [-1.0, 1.0, 1.0], atol=1e-6)
