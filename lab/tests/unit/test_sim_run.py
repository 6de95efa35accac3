"""End to end in-process: a short drive through the mapper, scored against the truth."""

import math

import numpy as np

from slopemap.core.params import CoreParams, GridParams
from slopemap_lab.sim.drive import Drive
from slopemap_lab.sim.lidar import LidarOptions
from slopemap_lab.sim.run import run_scene, truth_for
from slopemap_lab.sim.scenes import plane

FAST = LidarOptions(rings=32, azimuth_step_deg=1.0)
SMALL_GRID = CoreParams(grid=GridParams(size_m=24.0))


def test_a_plane_maps_to_its_slope_and_is_not_lethal():
    scene = plane(10.0, 60.0, half_extent_m=25.0)
    snap, m = run_scene(Drive(scene, lidar=FAST), SMALL_GRID, seconds=0.5, radius_m=8.0)
    assert m["frames"] == 6
    assert m["coverage"] > 0.6  # the ground within ~4 m of a 2 m mount is a blind spot
    assert m["slope_rmse_deg"] < 1.5
    assert m["dir_err_median_deg"] < 3.0
    assert snap.layers["lethal"][np.isfinite(snap.layers["slope"])].max() == 0
    t = truth_for(snap, scene, 16.7)
    assert t["slope"].shape == snap.shape


def test_a_steep_plane_is_lethal_where_known():
    scene = plane(25.0, 0.0, half_extent_m=25.0)
    _, m = run_scene(Drive(scene, lidar=FAST), SMALL_GRID, seconds=0.3, radius_m=8.0)
    assert m["lethal_recall"] > 0.95 and m["lethal_precision"] == 1.0
    assert math.isnan(m["veg_filter_removed_fraction"])  # no vegetation, nothing to remove
