"""The costmap as a navigation stack reads it: our CDR OccupancyGrid decodes back to the cost
layer, cell for cell, in world terms; a grid we cannot read says why."""

from __future__ import annotations

import numpy as np
import pytest

from slopemap.client import ClientError, Costmap
from slopemap.core.pose import Pose
from slopemap.core.snapshot import MapSnapshot
from slopemap.wire import encode_occupancy_grid_cdr
from slopemap.wire.cdr import OCCUPANCY_GRID, deserialize, serialize


def _snapshot(cost):
    return MapSnapshot(seq=3, stamp_ns=1_700_000_000_123_456_789, resolution_m=0.25, origin_ix=-8, origin_iy=4,
                       vehicle=Pose(0, (0.0, 0.0, 0.0)), layers={"cost": cost})


def test_the_costmap_decodes_to_the_cost_layer_it_was_made_of():
    cost = np.array([[0, -1, 100], [7, 0, 100]], np.int8)
    cm = Costmap.from_cdr(encode_occupancy_grid_cdr(_snapshot(cost), "odom"))
    assert cm.stamp_ns == 1_700_000_000_123_456_789 and cm.frame_id == "odom"
    assert cm.resolution_m == pytest.approx(0.25) and cm.origin_m == pytest.approx((-2.0, 1.0))
    np.testing.assert_array_equal(cm.cost, cost)


def test_world_points_read_their_cell_and_outside_reads_unknown():
    cost = np.array([[0, -1, 100], [7, 0, 100]], np.int8)
    cm = Costmap.from_cdr(encode_occupancy_grid_cdr(_snapshot(cost), "odom"))
    assert cm.value(-2.0 + 2.5 * 0.25, 1.0 + 0.5 * 0.25) == 100  # row 0, col 2
    assert cm.value(-2.0 + 0.5 * 0.25, 1.0 + 1.5 * 0.25) == 7  # row 1 (north of row 0), col 0
    assert cm.value(-3.0, 1.1) == -1 and cm.value(-1.8, 0.9) == -1


def test_a_rotated_or_short_grid_is_refused_with_the_reason():
    payload = encode_occupancy_grid_cdr(_snapshot(np.zeros((2, 2), np.int8)), "odom")
    msg = deserialize(payload, OCCUPANCY_GRID)
    msg.info.origin.orientation.z, msg.info.origin.orientation.w = 0.7071, 0.7071
    with pytest.raises(ClientError, match="unrotated") as err:
        Costmap.from_cdr(serialize(msg, OCCUPANCY_GRID))
    assert err.value.reason == "bad_reply"
    msg = deserialize(payload, OCCUPANCY_GRID)
    msg.data = msg.data[:3]
    with pytest.raises(ClientError, match="3 cells for 2x2"):
        Costmap.from_cdr(serialize(msg, OCCUPANCY_GRID))
    with pytest.raises(ClientError, match="does not decode"):
        Costmap.from_cdr(b"\x00\x01\x00\x00junk")
