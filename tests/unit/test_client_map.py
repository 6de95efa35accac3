"""The client's map: cell look-ups, headings between bins, speed limits, unknown said as such."""

from __future__ import annotations

import math
import types

import numpy as np
import pytest

from slopemap.client import ClientError, SlopeMap
from slopemap.core.layers import HEADINGS_BLOCKED, SLOPE, SPEED_LIMIT, UNKNOWN_U16
from slopemap.core.pose import Pose
from slopemap.core.snapshot import MapSnapshot
from slopemap.wire import decode_grid_map_msgpack, encode_grid_map_msgpack


def _map(blocked: list[list[int]], *, bins: int | None = 8, speed: list[list[float]] | None = None) -> SlopeMap:
    b = np.array(blocked, np.uint16)
    slope = np.where(b == UNKNOWN_U16, np.nan, 0.1).astype(np.float32)
    s = np.array(speed, np.float32) if speed is not None else np.where(b == UNKNOWN_U16, np.nan, 2.0).astype(np.float32)
    return SlopeMap(seq=1, stamp_ns=0, frame_id="odom", resolution_m=0.5, origin_m=(-1.0, 2.0),
                    vehicle=Pose(0, (0.0, 0.0, 0.0)),
                    layers=types.MappingProxyType({SLOPE: slope, HEADINGS_BLOCKED: b, SPEED_LIMIT: s}),
                    heading_bins=bins)


def test_world_to_cell_and_back_to_the_centre():
    m = _map([[0, 0, 0], [0, 0, 0]])
    assert m.world_to_cell(-1.0, 2.0) == (0, 0)
    assert m.world_to_cell(0.26, 2.74) == (1, 2)
    assert m.cell_centre((1, 2)) == (0.25, 2.75)
    assert m.world_to_cell(0.5, 2.0) is None and m.world_to_cell(-1.01, 2.0) is None
    assert m.world_to_cell(0.0, 3.0) is None


def test_a_heading_on_a_bin_reads_that_bin_alone():
    m = _map([[0b0000_0100]])  # bin 2 of 8 = 90 deg blocked
    assert not m.allowed((0, 0), math.pi / 2)
    assert m.allowed((0, 0), math.pi / 4) and m.allowed((0, 0), 3 * math.pi / 4)


def test_between_two_bins_the_stricter_of_the_two_decides():
    m = _map([[0b0000_0100]])
    assert not m.allowed((0, 0), math.radians(60))  # between bins 1 (45) and 2 (90)
    assert not m.allowed((0, 0), math.radians(120))  # between 2 and 3
    assert m.allowed((0, 0), math.radians(30))  # between 0 and 1, both free


def test_nearest_reads_the_nearest_bin_only():
    m = _map([[0b0000_0100]])
    assert m.allowed((0, 0), math.radians(60), nearest=True)  # nearest is bin 1
    assert not m.allowed((0, 0), math.radians(70), nearest=True)  # nearest is bin 2


def test_headings_wrap_round_the_circle():
    m = _map([[0b1000_0001]])  # bins 0 and 7 (315 deg) blocked
    assert not m.allowed((0, 0), -math.radians(20)) and not m.allowed((0, 0), 2 * math.pi)
    assert m.allowed((0, 0), math.radians(90))


def test_unknown_and_outside_are_never_allowed():
    m = _map([[UNKNOWN_U16, 0]])
    assert not m.allowed((0, 0), 0.0) and m.allowed((0, 1), 0.0)
    assert not m.allowed(None, 0.0)
    assert not m.known((0, 0)) and m.known((0, 1))


def test_the_speed_limit_of_a_cell_is_nan_when_unknown_or_outside():
    m = _map([[UNKNOWN_U16, 0, 0xFF]], speed=[[np.nan, 2.5, 0.0]])
    assert math.isnan(m.speed_limit((0, 0))) and math.isnan(m.speed_limit(None))
    assert m.speed_limit((0, 1)) == 2.5 and m.speed_limit((0, 2)) == 0.0


def test_without_heading_bins_the_map_says_so():
    with pytest.raises(ClientError) as err:
        _map([[0]], bins=None).allowed((0, 0), 0.0)
    assert err.value.reason == "no_heading_bins"


def test_a_layer_the_map_does_not_carry_is_named():
    m = SlopeMap.from_gridmap(decode_grid_map_msgpack(encode_grid_map_msgpack(_snapshot(), [SLOPE], "odom")))
    with pytest.raises(ClientError, match="no layer 'speed_limit'") as err:
        m.speed_limit((0, 0))
    assert err.value.reason == "missing_layer"


def _snapshot() -> MapSnapshot:
    layers = {SLOPE: np.full((2, 3), 0.2, np.float32), HEADINGS_BLOCKED: np.array([[1, 2, 3], [0, 65535, 7]], np.uint16),
              SPEED_LIMIT: np.array([[1, 2, 3], [4, np.nan, 0]], np.float32)}
    return MapSnapshot(seq=9, stamp_ns=1_700_000_000_000_000_123, resolution_m=0.25, origin_ix=4, origin_iy=-8,
                       vehicle=Pose(0, (1.0, -1.5, 0.2)), layers=types.MappingProxyType(layers))


def test_a_gridmap_round_trips_into_the_client_map():
    m = SlopeMap.from_gridmap(decode_grid_map_msgpack(encode_grid_map_msgpack(_snapshot(), None, "odom")), heading_bins=16)
    assert (m.seq, m.stamp_ns, m.frame_id, m.resolution_m, m.origin_m) == (9, 1_700_000_000_000_000_123, "odom",
                                                                          0.25, (1.0, -2.0))
    assert m.shape == (2, 3) and m.vehicle.position == (1.0, -1.5, 0.2)
    assert m.blocked_bits((1, 1)) == UNKNOWN_U16 and m.blocked_bits((1, 2)) == 7
    assert m.layers[HEADINGS_BLOCKED].dtype == np.uint16
