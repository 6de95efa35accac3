"""From the heading layers to the heading planner's inputs: unknown cells open at a lower speed,
blocked headings grown by the footprint, lethal cells closed to every heading, and a coarser grid
that is never more permissive than the map."""

from __future__ import annotations

import numpy as np
import pytest

from slopemap_lab.plan.layers import heading_inputs

N = 16
R = 0.3


def _layers(rows=12, cols=12, bits=0, speed=3.0):
    return np.full((rows, cols), bits, np.uint16), np.full((rows, cols), speed, np.float32)


def test_unknown_cells_allow_every_heading_at_the_unknown_speed():
    bits, speed = _layers()
    bits[0, 0], speed[0, 0] = 0xFFFF, np.nan
    out = heading_inputs(bits, speed, N, R, footprint_radius_m=0.0, unknown_speed_mps=1.5)
    assert out.allowed[:, 0, 0].all() and out.speed_mps[0, 0] == 1.5 and not out.known[0, 0]
    assert out.speed_mps[5, 5] == pytest.approx(3.0) and out.known[5, 5]


def test_a_blocked_heading_spreads_over_the_footprint_and_no_further():
    bits, speed = _layers()
    bits[6, 6] = 1 << 4  # heading 90 deg blocked at one cell
    out = heading_inputs(bits, speed, N, R, footprint_radius_m=0.6)  # two cells
    assert not out.allowed[4, 6, 6] and not out.allowed[4, 6, 8] and not out.allowed[4, 4, 6]
    assert out.allowed[4, 6, 9] and out.allowed[4, 3, 6]
    assert out.allowed[[k for k in range(N) if k != 4], 6, 6].all()  # the other headings stay open


def test_a_lethal_cell_closes_every_heading():
    bits, speed = _layers()
    speed[3, 3] = 0.0
    out = heading_inputs(bits, speed, N, R, footprint_radius_m=0.0)
    assert not out.allowed[:, 3, 3].any() and out.allowed[:, 3, 4].all()


def test_a_coarse_cell_blocks_what_any_of_its_known_cells_blocks_and_goes_at_its_slowest():
    bits, speed = _layers(4, 4)
    bits[1, 1] = 1 << 2
    speed[0, 1] = 1.0
    bits[3, 3], speed[3, 3] = 0xFFFF, np.nan  # an unknown cell does not make its block unknown
    out = heading_inputs(bits, speed, N, R, factor=2, footprint_radius_m=0.0)
    assert out.allowed.shape == (N, 2, 2) and out.resolution_m == pytest.approx(0.6)
    assert not out.allowed[2, 0, 0] and out.allowed[2, 0, 1] and out.allowed[2, 1, 1]
    assert out.speed_mps[0, 0] == pytest.approx(1.0) and out.speed_mps[1, 1] == pytest.approx(3.0)
    assert out.known.all()


def test_a_window_that_does_not_divide_by_the_factor_keeps_its_edge_cells():
    bits, speed = _layers(5, 5)
    bits[4, 4] = 1
    out = heading_inputs(bits, speed, N, R, factor=2, footprint_radius_m=0.0)
    assert out.allowed.shape == (N, 3, 3) and not out.allowed[0, 2, 2]


def test_bad_factor_or_unknown_speed_is_a_value_error():
    bits, speed = _layers()
    with pytest.raises(ValueError, match="factor"):
        heading_inputs(bits, speed, N, R, factor=0)
    with pytest.raises(ValueError, match="unknown_speed_mps"):
        heading_inputs(bits, speed, N, R, unknown_speed_mps=0.0)
