"""Wild returns (multipath, rain, dust, retro-reflectors) never reach the fusion: a cloud with one
leaves the map as the clean clouds make it, against the analytic slope of a plane."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slopemap.core import layers
from slopemap.core.mapper import SlopeMapper
from slopemap.core.params import CoreParams, GridParams, InstantParams
from slopemap.core.pose import Pose

SLOPE_DEG = 5.0
PARAMS = CoreParams(grid=GridParams(resolution_m=0.3, size_m=20.0))


def _plane(rng: np.random.Generator) -> np.ndarray:
    """A dense cloud of the plane z = tan(5 deg) x around the vehicle, (N, 3) float32."""
    xy = rng.uniform(-9.0, 9.0, size=(40_000, 2))
    return np.column_stack([xy, math.tan(math.radians(SLOPE_DEG)) * xy[:, 0]]).astype(np.float32)


def _drive(wild: dict[int, np.ndarray], clouds: int = 28, params: CoreParams = PARAMS):
    """The last snapshot of ``clouds`` scans of the plane; scan k also holds the points ``wild[k]``."""
    rng = np.random.default_rng(3)
    mapper = SlopeMapper(params)
    snap = None
    for k in range(clouds):
        xyz = _plane(rng)
        if k in wild:
            xyz = np.concatenate([xyz, wild[k].astype(np.float32)])
        snap = mapper.update(xyz, None, Pose(k * 100_000_000, (0.0, 0.0, 0.0)))
    return snap


def _slope_error_deg(snap) -> np.ndarray:
    slope = snap.layers[layers.SLOPE]
    known = np.isfinite(slope)
    return np.abs(np.degrees(slope[known]) - SLOPE_DEG)


@pytest.mark.parametrize("z_m", [1e6, 40.0, -30.0])
def test_one_wild_point_leaves_no_trace_in_the_slope(z_m):
    clean = _drive({})
    wild = _drive({0: np.array([[2.05, -3.05, z_m]])})
    assert _slope_error_deg(wild).max() < 1.0
    # the wild point's cell was a hole in that cloud, filled from its row and column
    a, b = clean.layers[layers.SLOPE], wild.layers[layers.SLOPE]
    assert np.array_equal(np.isfinite(a), np.isfinite(b))
    assert np.degrees(np.nanmax(np.abs(a - b))) < 0.2


def test_wild_points_in_some_clouds_move_no_cell_by_a_degree():
    rng = np.random.default_rng(9)
    wild = {k: np.column_stack([rng.uniform(-8, 8, (3, 2)), rng.uniform(5.0, 1e4, 3)]) for k in (2, 11, 19)}
    clean, noisy = _drive({}), _drive(wild)
    both = np.isfinite(clean.layers[layers.SLOPE]) & np.isfinite(noisy.layers[layers.SLOPE])
    moved = np.degrees(np.abs(clean.layers[layers.SLOPE][both] - noisy.layers[layers.SLOPE][both]))
    assert moved.max() < 1.0
    assert not (noisy.layers[layers.LETHAL] == 1).any()


def test_the_update_counts_the_cells_it_emptied():
    snap = _drive({0: np.array([[2.05, -3.05, 1e6]])}, clouds=1)
    assert snap.stats.cells_spiked == 1


def test_with_the_spike_test_off_a_wild_point_is_mapped_as_the_paper_would():
    off = CoreParams(grid=PARAMS.grid, instant=InstantParams(spike_max_m=0.0))
    snap = _drive({0: np.array([[2.05, -3.05, 1e6]])}, clouds=1, params=off)
    assert snap.stats.cells_spiked == 0 and _slope_error_deg(snap).max() > 45.0
