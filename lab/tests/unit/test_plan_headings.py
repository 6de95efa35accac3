"""Paths over (cell, heading): straight on open ground, through gaps, along the fall line of a
hillside whose cross-slope headings are blocked, never into a known-blocked heading."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slopemap_lab.plan import allowed_from_bits, cost_to_go, heading_steps, plan, step_costs

R = 0.5  # m per cell
N = 16


def _allowed(rows=30, cols=30, bits=0, known=True):
    return allowed_from_bits(np.full((rows, cols), bits, np.uint16), N, np.full((rows, cols), known))


def _moves(path):
    """``(row, col, heading)`` of each state the vehicle leaves by a step (not a turn)."""
    return [a for a, b in zip(path.states, path.states[1:]) if a[:2] != b[:2]]


def test_on_open_ground_the_path_is_straight_and_costs_its_length_over_the_speed_and_its_turns():
    steps = step_costs(_allowed(), np.full((30, 30), 2.0), R)
    path = plan(steps, (0, 0, 0), (20, 20), turn_s=0.5)
    assert path is not None and path.states[-1][:2] == (20, 20)
    # two turns (0 -> 45 deg), then 20 diagonal steps
    assert path.cost_s == pytest.approx(2 * 0.5 + 20 * math.hypot(1, 1) * R / 2.0)
    assert {k for _, _, k in _moves(path)} == {2}


def test_the_slower_end_of_a_step_sets_its_time():
    speed = np.full((3, 3), 4.0)
    speed[1, 2] = 1.0
    steps = step_costs(_allowed(3, 3), speed, R)
    assert steps[0, 1, 1] == pytest.approx(R / 1.0) and steps[0, 1, 0] == pytest.approx(R / 4.0)


def test_a_wall_is_passed_through_its_gap():
    allowed = _allowed(bits=0)
    allowed[:, 10:13, :] = False  # rows 10-12 blocked for every heading...
    allowed[:, 10:13, 25] = True  # ...but for a gap at column 25
    path = plan(step_costs(allowed, np.full((30, 30), 2.0), R), (2, 2, 4), (25, 2), turn_s=0.2)
    assert path is not None
    assert all(c == 25 for r, c in path.cells if 10 <= r <= 12)


def test_a_hillside_band_is_crossed_along_its_fall_line():
    rows = cols = 30
    bits = np.zeros((rows, cols), np.uint16)
    fall_line = {3, 4, 5, 11, 12, 13}  # about north and south: up and down the slope
    bits[10:20, :] = sum(1 << k for k in range(N) if k not in fall_line)
    allowed = allowed_from_bits(bits, N, np.ones((rows, cols), bool))
    path = plan(step_costs(allowed, np.full((rows, cols), 2.0), R), (2, 2, 0), (27, 27), turn_s=0.2)
    assert path is not None and path.states[-1][:2] == (27, 27)
    in_band = [k for r, c, k in _moves(path) if 10 <= r < 20]
    assert in_band and set(in_band) <= fall_line
    # an isotropic path would cross diagonally; this one turns onto the fall line first
    assert 4 in in_band or 3 in in_band or 5 in in_band


def test_no_path_when_the_goal_is_walled_in():
    allowed = _allowed()
    allowed[:, 14:17, 14:17] = False
    allowed[:, 15, 15] = True  # the goal itself is free, its ring is not
    steps = step_costs(allowed, np.full((30, 30), 2.0), R)
    assert plan(steps, (0, 0, 0), (15, 15), turn_s=0.2) is None
    assert np.isinf(cost_to_go(steps, (15, 15), 0.2)[:, 0, 0]).all()


def test_unknown_cells_allow_every_heading_and_known_blocked_ones_none():
    bits = np.full((2, 3), 0xFFFF, np.uint16)
    known = np.array([[True, False, True], [True, True, True]])
    bits[1, :] = 0b10  # heading 1 blocked on the second row
    allowed = allowed_from_bits(bits, N, known)
    assert allowed[:, 0, 1].all() and not allowed[:, 0, 0].any()
    assert not allowed[1, 1, 0] and allowed[0, 1, 0] and allowed[2, 1, 0]


def test_a_two_cell_step_needs_the_cell_it_passes():
    allowed = _allowed(5, 5)
    allowed[1, 3, 1] = False  # heading 1 steps 2 cols, 1 row: from (2, 0) it passes (3, 1)
    steps = step_costs(allowed, np.full((5, 5), 2.0), R)
    assert math.isinf(steps[1, 2, 0])
    assert steps[1, 0, 0] == pytest.approx(math.hypot(2, 1) * R / 2.0)


def test_heading_bins_the_steps_cannot_follow_are_refused():
    assert len(heading_steps(8)) == 8 and heading_steps(4) == ((1, 0), (0, 1), (-1, 0), (0, -1))
    with pytest.raises(ValueError, match="4, 8 or 16"):
        heading_steps(12)
    with pytest.raises(ValueError, match="turn_s"):
        cost_to_go(np.zeros((4, 2, 2)), (0, 0), 0.0)
