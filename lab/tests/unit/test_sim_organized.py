"""Organized clouds: the (rings, azimuths) layout, no-returns where rays returned nothing, times."""

import numpy as np
import pytest

from slopemap.core.pose import Pose
from slopemap_lab.sim.drive import Drive
from slopemap_lab.sim.lidar import LidarOptions, scan
from slopemap_lab.sim.organized import NONE_KIND, organized_frames, organized_scan
from slopemap_lab.sim.scenes import plane

OPTS = LidarOptions(rings=16, fov_min_deg=-25.0, fov_max_deg=15.0, azimuth_step_deg=4.0, dropout=0.1,
                    sweep_s=0.1)
SCENE = plane(5.0, 0.0, half_extent_m=30.0)
POSE = Pose(123, (0.0, 0.0, 0.0))


@pytest.mark.parametrize("no_return", ["nan", "zero"])
def test_organized_output_has_no_returns_exactly_where_the_ray_returned_nothing(no_return):
    o = organized_scan(SCENE, POSE, OPTS, np.random.default_rng(3), no_return=no_return)
    s = scan(SCENE, POSE, OPTS, np.random.default_rng(3))
    n_az = len(OPTS.azimuths_rad)
    assert o.shape == (16, n_az) and o.xyz.shape == (16, n_az, 3) and o.xyz.dtype == np.float32
    returned = np.zeros((16, n_az), bool)
    returned[s.ring, s.column] = True
    np.testing.assert_array_equal(o.valid, returned)
    assert 0.3 < o.valid.mean() < 0.9  # upward rings and dropouts leave holes
    marked = np.isnan(o.xyz).all(axis=2) if no_return == "nan" else (o.xyz == 0).all(axis=2)
    np.testing.assert_array_equal(marked, ~o.valid)
    assert np.isfinite(o.xyz[o.valid]).all() and not (o.xyz[o.valid] == 0).all(axis=1).any()
    np.testing.assert_array_equal(o.xyz[s.ring, s.column], s.xyz_sensor)
    assert (o.range_m[~o.valid] == 0).all() and (o.intensity[~o.valid] == 0).all()
    assert (o.kind[~o.valid] == NONE_KIND).all() and not o.is_ground[~o.valid].any()
    assert o.is_ground[o.valid].all() and o.stamp_ns == 123


def test_organized_rows_are_rings_and_times_increase_along_each_row_within_the_sweep():
    o = organized_scan(SCENE, POSE, OPTS)
    np.testing.assert_array_equal(o.ring, np.arange(16)[:, None] * np.ones((1, o.shape[1]), np.uint16))
    assert o.time_offset_ns.dtype == np.uint32
    assert np.all(np.diff(o.time_offset_ns.astype(np.int64), axis=1) > 0)
    assert o.time_offset_ns.min() == 0 and o.time_offset_ns.max() < 0.1e9
    # Elevation grows with the row: the mean height of returned points on each row increases.
    z = np.where(o.valid, o.xyz[..., 2], np.nan)
    rows = np.flatnonzero(o.valid.any(axis=1))
    assert np.all(np.diff(np.nanmean(z[rows] / o.range_m[rows].clip(1e-6), axis=1)) > 0)


def test_a_drives_organized_frames_are_its_scans_laid_out():
    drive = Drive(SCENE, lidar=OPTS, lidar_rate_hz=10.0)
    frames = list(organized_frames(drive, 0.1, no_return="zero"))
    assert [f.stamp_ns for f in frames] == drive.stamps(0.1)
    assert all(f.cloud.no_return == "zero" and f.cloud.shape == (16, 90) for f in frames)
    with pytest.raises(ValueError, match="no_return"):
        organized_scan(SCENE, POSE, OPTS, no_return="inf")
