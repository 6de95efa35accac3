"""Per-point times of real drivers' PointCloud2 layouts, and organized clouds as they come."""

from __future__ import annotations

import numpy as np
import pytest

from slopemap import wire

STAMP_NS = 1_700_000_000_123_456_789
#: Ouster's driver layout: point_step 48, padding after z, (0, 0, 0) for no return.
OUSTER = np.dtype({"names": ["x", "y", "z", "intensity", "t", "reflectivity", "ring", "ambient", "range"],
                   "formats": ["<f4", "<f4", "<f4", "<f4", "<u4", "<u2", "<u2", "<u2", "<u4"],
                   "offsets": [0, 4, 8, 16, 20, 24, 26, 28, 32], "itemsize": 48})
#: Velodyne's: time in float32 s from the stamp.
VELODYNE = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("intensity", "<f4"), ("ring", "<u2"),
                     ("time", "<f4")])
#: Hesai's: absolute float64 s.
HESAI = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("intensity", "<f4"), ("timestamp", "<f8"),
                  ("ring", "<u2")])


def _organized(dtype: np.dtype, rings: int = 4, columns: int = 8) -> np.ndarray:
    pts = np.zeros((rings, columns), dtype)
    pts["x"] = np.arange(columns)[None, :] + 3.0
    pts["y"] = np.arange(rings)[:, None]
    pts["z"] = -1.5
    return pts


def test_ouster_t_is_nanoseconds_from_the_stamp_and_no_returns_decode_as_zeros():
    pts = _organized(OUSTER)
    pts["t"] = np.arange(8, dtype=np.uint32)[None, :] * 12_500_000  # 8 columns over 0.1 s
    for axis in ("x", "y", "z"):
        pts[axis][1, 2] = 0.0
    cloud = wire.decode_cloud(wire.encode_points_cdr(pts, STAMP_NS, "os_sensor"), point_times=True)
    assert cloud.xyz.shape == (32, 3) and not cloud.xyz[10].any()
    np.testing.assert_allclose(cloud.time_s.reshape(4, 8)[2], np.arange(8) * 0.0125, rtol=1e-6)


def test_velodyne_time_is_seconds_from_the_stamp_and_may_be_negative():
    pts = _organized(VELODYNE)
    pts["time"] = np.linspace(-0.1, 0.0, 8, dtype=np.float32)[None, :]
    pts[3]["x"] = np.nan  # a NaN row, as an organized driver with is_dense false sends it
    cloud = wire.decode_cloud(wire.encode_points_cdr(pts, STAMP_NS, "velodyne"), point_times=True)
    np.testing.assert_allclose(cloud.time_s[:8], np.linspace(-0.1, 0.0, 8), atol=1e-7)
    assert np.isnan(cloud.xyz[24:, 0]).all() and np.isfinite(cloud.xyz[:24]).all()


def test_an_absolute_timestamp_has_the_stamp_taken_off():
    pts = _organized(HESAI)
    pts["timestamp"] = STAMP_NS * 1e-9 + np.arange(8)[None, :] * 0.01
    cloud = wire.decode_cloud(wire.encode_points_cdr(pts, STAMP_NS, "hesai"), point_times=True)
    np.testing.assert_allclose(cloud.time_s[:8], np.arange(8) * 0.01, atol=2e-6)  # float64 s at 1.7e9: 0.2 us


def test_times_are_read_only_when_asked_and_none_without_a_time_field():
    pts = _organized(VELODYNE)
    assert wire.decode_cloud(wire.encode_points_cdr(pts, STAMP_NS, "v")).time_s is None
    plain = wire.encode_cloud_cdr(np.ones((5, 3), np.float32), None, STAMP_NS, "v")
    assert wire.decode_cloud(plain, point_times=True).time_s is None


def test_a_field_pointcloud2_cannot_hold_is_refused_by_the_encoder():
    with pytest.raises(ValueError, match="field 'v' of dtype"):
        wire.encode_points_cdr(np.zeros(3, [("x", "<f4"), ("v", "<c8")]), STAMP_NS, "f")
