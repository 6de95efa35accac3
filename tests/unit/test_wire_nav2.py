"""Nav2 without code: the speed mask in SpeedFilter's percent encoding and its CostmapFilterInfo,
both decoded with rosbags."""

from __future__ import annotations

import types

import numpy as np
import pytest

from slopemap.core.layers import COST, SPEED_LIMIT
from slopemap.core.pose import Pose
from slopemap.core.snapshot import MapSnapshot
from slopemap.wire import encode_costmap_filter_info_cdr, encode_occupancy_grid_cdr, encode_speed_mask_cdr, speed_mask
from slopemap.wire.cdr import COSTMAP_FILTER_INFO, OCCUPANCY_GRID, TYPESTORE
from slopemap.wire.nav2 import SPEED_FILTER_PERCENT


def _snapshot(speed: np.ndarray) -> MapSnapshot:
    rows, cols = speed.shape
    cost = np.where(np.isnan(speed), -1, np.where(speed == 0, 100, 0)).astype(np.int8)
    return MapSnapshot(seq=1, stamp_ns=1_700_000_000_500_000_000, resolution_m=0.5, origin_ix=-4, origin_iy=6,
                       vehicle=Pose(0, (0.0, 0.0, 0.0)),
                       layers=types.MappingProxyType({SPEED_LIMIT: speed.astype(np.float32), COST: cost}))


def test_the_mask_is_percent_of_the_maximum_speed_rounded():
    mask = speed_mask(np.array([[5.0, 2.5, 1.0, 1.26]], np.float32), 5.0)
    assert mask.tolist() == [[100, 50, 20, 25]] and mask.dtype == np.int8


def test_a_lethal_cell_is_the_slowest_percent_never_zero_which_means_no_limit():
    assert speed_mask(np.array([[0.0, 0.001]], np.float32), 5.0).tolist() == [[1, 1]]


def test_faster_than_the_maximum_is_one_hundred_percent():
    assert speed_mask(np.array([[7.0, 1e9]], np.float32), 5.0).tolist() == [[100, 100]]


def test_unknown_speed_is_unknown_in_the_mask():
    assert speed_mask(np.array([[np.nan, 2.5]], np.float32), 5.0).tolist() == [[-1, 50]]


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_a_maximum_speed_that_is_not_positive_is_refused(bad):
    with pytest.raises(ValueError, match="max_speed_mps"):
        speed_mask(np.zeros((1, 1), np.float32), bad)


def test_the_mask_decodes_with_rosbags_on_the_costmap_window():
    speed = np.array([[5.0, 2.5, np.nan], [0.0, 1.0, 4.0]], np.float32)
    snap = _snapshot(speed)
    mask = TYPESTORE.deserialize_cdr(encode_speed_mask_cdr(snap, "odom", 5.0), OCCUPANCY_GRID)
    cost = TYPESTORE.deserialize_cdr(encode_occupancy_grid_cdr(snap, "odom"), OCCUPANCY_GRID)
    assert mask.header.frame_id == "odom" and mask.header.stamp.sec == 1_700_000_000
    for field in ("resolution", "width", "height"):
        assert getattr(mask.info, field) == getattr(cost.info, field)
    assert (mask.info.origin.position.x, mask.info.origin.position.y) == (-2.0, 3.0)
    assert np.asarray(mask.data).reshape(2, 3).tolist() == [[100, 50, -1], [1, 20, 80]]


def test_the_filter_info_decodes_with_rosbags_and_its_formula_gives_the_speed_limit():
    raw = encode_costmap_filter_info_cdr(1_700_000_000_250_000_000, "odom", "/slope_map/speed_mask")
    info = TYPESTORE.deserialize_cdr(raw, COSTMAP_FILTER_INFO)
    assert info.type == SPEED_FILTER_PERCENT == 1
    assert (info.base, info.multiplier) == (0.0, 1.0)
    assert info.filter_mask_topic == "/slope_map/speed_mask"
    assert (info.header.frame_id, info.header.stamp.nanosec) == ("odom", 250_000_000)
    speed = np.array([[5.0, 2.5, 1.0, 3.3]], np.float32)
    mask = speed_mask(speed, 5.0).astype(np.float64)
    # Nav2: limit in percent of the maximum = base + multiplier * mask
    np.testing.assert_allclose((info.base + info.multiplier * mask) / 100.0 * 5.0, speed, atol=0.5 / 100 * 5.0)


def test_a_mask_of_another_shape_than_the_window_is_refused():
    snap = _snapshot(np.ones((2, 3), np.float32))
    with pytest.raises(ValueError, match="like the snapshot"):
        encode_occupancy_grid_cdr(snap, "odom", np.zeros((3, 2), np.int8))
