"""The isotropic planner on hand-made costmaps: lethal cells grown by the footprint and never
crossed, unknown cells crossed at a price, slopes ignored when asked, and no path said as None."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slopemap_lab.plan.grid import LETHAL, UNKNOWN, GridCosts, cell_times, disc, free_start, inflate, shortest_path

R = 0.5  # m per cell


def _free(rows=20, cols=20):
    return np.zeros((rows, cols), np.int8)


def test_a_disc_holds_the_cells_whose_centres_are_within_its_radius():
    d = disc(2.0)
    assert d.shape == (5, 5) and d.sum() == 13  # 1 + 4 + 4 + 4 (the corners at sqrt 8 are out)
    assert d[2, 0] == 1 and d[0, 0] == 0


def test_inflation_grows_a_cell_by_the_radius_and_not_further():
    mask = np.zeros((11, 11), bool)
    mask[5, 5] = True
    grown = inflate(mask, 1.0, R)  # two cells
    assert grown[5, 3] and grown[5, 7] and grown[3, 5] and not grown[5, 2] and not grown[3, 3]
    assert np.array_equal(inflate(mask, 0.4, R), mask)  # under one cell: nothing to grow


def test_lethal_cells_and_their_footprint_are_impassable_and_free_ones_cost_one_over_the_speed():
    cost = _free()
    cost[10, 10] = LETHAL
    t = cell_times(cost, R, GridCosts(nominal_speed_mps=2.0, footprint_radius_m=1.0))
    assert np.isinf(t[10, 10]) and np.isinf(t[10, 12]) and np.isinf(t[8, 10])
    assert t[10, 13] == pytest.approx(0.5) and t[0, 0] == pytest.approx(0.5)


def test_unknown_cells_cost_their_penalty_more_and_graded_ones_their_weight():
    cost = _free()
    cost[0, 0], cost[0, 1] = UNKNOWN, 99
    t = cell_times(cost, R, GridCosts(nominal_speed_mps=1.0, unknown_penalty=0.25, graded_weight=2.0))
    assert t[0, 0] == pytest.approx(1.25) and t[0, 1] == pytest.approx(3.0)


def test_the_speed_limit_prices_known_cells_and_a_zero_limit_forbids_them():
    cost = _free(3, 3)
    speed = np.full((3, 3), 4.0, np.float32)
    speed[1, 1], speed[2, 2] = 0.0, np.nan
    t = cell_times(cost, R, GridCosts(nominal_speed_mps=2.0, footprint_radius_m=0.0), speed)
    assert t[0, 0] == pytest.approx(0.25) and np.isinf(t[1, 1]) and t[2, 2] == pytest.approx(0.5)


def test_with_slopes_ignored_a_lethal_cell_is_free_ground_and_unknown_keeps_its_penalty():
    cost = _free(2, 2)
    cost[0, 0], cost[1, 1] = LETHAL, UNKNOWN
    t = cell_times(cost, R, GridCosts(nominal_speed_mps=1.0, unknown_penalty=0.5, use_slope_cost=False))
    assert t[0, 0] == pytest.approx(1.0) and t[1, 1] == pytest.approx(1.5)


def test_a_wall_is_passed_through_its_gap_and_never_crossed():
    cost = _free(30, 30)
    cost[:, 15] = LETHAL
    cost[25:, 15] = 0  # a gap of five cells at the top
    t = cell_times(cost, R, GridCosts(footprint_radius_m=0.5))
    cells, total_s = shortest_path(t, (2, 2), (2, 28), R)
    assert cells[0] == (2, 2) and cells[-1] == (2, 28)
    crossing = [r for r, c in cells if c == 15]
    assert crossing and min(crossing) >= 26  # through the gap, a footprint clear of its edges
    assert total_s > 2 * math.hypot(24, 13) * R / 3.0  # longer than the straight line


def test_no_path_when_a_wall_closes_the_way():
    cost = _free()
    cost[:, 10] = LETHAL
    assert shortest_path(cell_times(cost, R, GridCosts()), (5, 2), (5, 18), R) is None


def test_a_vehicle_inside_a_footprint_margin_may_drive_out_but_a_lethal_start_stays_closed():
    cost = _free()
    cost[10, 10] = LETHAL
    t = cell_times(cost, R, GridCosts(footprint_radius_m=1.0))
    assert np.isinf(t[10, 11])
    freed = free_start(t, (10, 11), cost)
    assert math.isfinite(freed[10, 11]) and np.isinf(freed[10, 10])
    assert np.isinf(free_start(t, (10, 10), cost)[10, 10])
    assert shortest_path(freed, (10, 11), (10, 19), R) is not None


def test_start_or_goal_outside_the_map_is_a_value_error():
    with pytest.raises(ValueError, match="goal cell"):
        shortest_path(np.ones((5, 5)), (0, 0), (5, 0), R)


def test_bad_pricing_names_the_field():
    with pytest.raises(ValueError, match="unknown_penalty"):
        GridCosts(unknown_penalty=-1.0)
    with pytest.raises(ValueError, match="nominal_speed_mps"):
        GridCosts(nominal_speed_mps=0.0)
