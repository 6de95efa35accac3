"""The rolling window: whole-cell moves, exact retention, no drift, stable tiles."""

import dataclasses
import math

import numpy as np
import pytest

from slopemap.core import grid
from slopemap.core import layers
from slopemap.core.mapper import FusedState, SlopeMapper
from slopemap.core.params import CoreParams, GridParams
from slopemap.core.pose import Pose
from slopemap.core.tiles import extract_tile, tile_indices


def test_centred_origin_puts_the_vehicle_cell_at_the_centre_index():
    assert grid.centred_origin(0.0, 0.0, 0.3, 167) == (-83, -83)
    assert grid.centred_origin(-0.01, 0.31, 0.3, 167) == (-84, -82)
    ix0, iy0 = grid.centred_origin(1234.5, -987.6, 0.3, 1000)
    assert (math.floor(1234.5 / 0.3) - ix0, math.floor(-987.6 / 0.3) - iy0) == (500, 500)


@pytest.mark.parametrize("dx, dy", [(1, 0), (0, 1), (-2, 3), (4, -4), (-5, -1)])
def test_shift_retains_values_bit_exactly_and_clears_the_exposed_band(dx, dy):
    rng = np.random.default_rng(0)
    a = rng.normal(size=(7, 8)).astype(np.float32)
    out = grid.shift_window(a, dx, dy, np.nan)
    rows, cols = a.shape
    for r in range(rows):
        for c in range(cols):
            sr, sc = r + dy, c + dx
            if 0 <= sr < rows and 0 <= sc < cols:
                assert out[r, c].tobytes() == a[sr, sc].tobytes()
            else:
                assert math.isnan(out[r, c])
    assert np.isnan(out).sum() == rows * cols - (rows - abs(dy)) * (cols - abs(dx))


def test_shift_beyond_the_window_clears_everything_and_zero_shift_is_identity():
    a = np.ones((5, 5), np.float32)
    assert np.isnan(grid.shift_window(a, 5, 0, np.nan)).all()
    assert not grid.shift_window(a.astype(bool), -1, 7, False).any()
    assert grid.shift_window(a, 0, 0, np.nan) is a


def test_fused_state_moves_every_layer_together():
    s = FusedState.empty(0, 0, 5, "vector")
    values = np.arange(25, dtype=np.float32).reshape(5, 5)
    s = s.replaced(grad_x=values, grad_known=values > 3, roughness=values)
    m = s.moved_to(2, 1)
    assert (m.origin_ix, m.origin_iy) == (2, 1)
    # world cell (ix=3, iy=2) was at [2, 3], now at [1, 1]
    assert m["grad_x"][1, 1] == values[2, 3] and m["roughness"][1, 1] == values[2, 3]
    assert m["grad_known"][1, 1] and not m["grad_known"][4, 4]
    assert np.isnan(m["roughness"][4, 4]) and np.isnan(m["grad_y"]).all()
    assert set(m.arrays) == set(s.arrays)


def _flat_cloud(cx, cy, half=6.0, step=0.1):
    g = np.arange(-half, half, step)
    x, y = np.meshgrid(g + cx, g + cy)
    return np.column_stack([x.ravel(), y.ravel(), 0.1 * x.ravel()]).astype(np.float64)


def test_mapper_moves_in_whole_cells_keeping_retained_cells_exact():
    params = CoreParams(grid=GridParams(resolution_m=0.5, size_m=15.0))
    m = SlopeMapper(params)
    s1 = m.update(_flat_cloud(0, 0), None, Pose(1, (0.0, 0.0, 0.0)))
    s2 = m.update(np.empty((0, 3)), None, Pose(2, (2.2, -0.9, 0.0)))  # no points: only the move
    dx, dy = s2.origin_ix - s1.origin_ix, s2.origin_iy - s1.origin_iy
    assert s2.stats.moved_cells == (dx, dy) == (4, -2)
    for name in (layers.SLOPE, layers.SLOPE_DIR, layers.SLOPE_VAR):
        a, b = s1.layers[name], s2.layers[name]
        np.testing.assert_array_equal(b[2:, : b.shape[1] - 4], a[: a.shape[0] - 2, 4:])  # bit-exact incl. NaN
        assert np.isnan(b[:2]).all() and np.isnan(b[:, -4:]).all()  # entering cells unknown
    assert (s2.layers[layers.COST][:2] == layers.UNKNOWN_COST).all()


def test_ten_km_of_random_steps_leaves_no_drift_and_tiles_match_the_lattice():
    rng = np.random.default_rng(42)
    r, cells, tile = 0.3, 167, 64
    x = y = 0.0
    origin = grid.centred_origin(x, y, r, cells)
    travelled = 0.0
    while travelled < 10_000.0:
        step = rng.uniform(0.0, 3.0)
        heading = rng.uniform(-math.pi, math.pi)
        x += step * math.cos(heading)
        y += step * math.sin(heading)
        travelled += step
        new = grid.centred_origin(x, y, r, cells)
        # The origin is derived from the lattice, never accumulated: moving and jumping agree.
        assert new == (math.floor(x / r) - cells // 2, math.floor(y / r) - cells // 2)
        origin = new
    ix0, iy0 = origin
    for tx, ty in tile_indices(ix0, iy0, (cells, cells), tile):
        assert tx == math.floor(tx * tile / tile)
        assert tx * tile <= ix0 + cells - 1 and (tx + 1) * tile > ix0
        assert ty * tile <= iy0 + cells - 1 and (ty + 1) * tile > iy0


def test_tiles_are_world_anchored_and_unknown_outside_the_window():
    params = CoreParams(grid=GridParams(resolution_m=0.5, size_m=15.0, tile_size=8))
    m = SlopeMapper(params)
    snap = m.update(_flat_cloud(0.3, -0.4), None, Pose(1, (0.3, -0.4, 0.0)))
    tiles = tile_indices(snap.origin_ix, snap.origin_iy, snap.shape, 8)
    covered = np.zeros(snap.shape, int)
    for tx, ty in tiles:
        arr = extract_tile(snap, layers.SLOPE, tx, ty, 8)
        assert arr.shape == (8, 8) and arr.dtype == np.float32
        for r in range(8):
            for c in range(8):
                ix, iy = tx * 8 + c, ty * 8 + r
                row, col = iy - snap.origin_iy, ix - snap.origin_ix
                if 0 <= row < snap.shape[0] and 0 <= col < snap.shape[1]:
                    covered[row, col] += 1
                    assert arr[r, c].tobytes() == snap.layers[layers.SLOPE][row, col].tobytes()
                else:
                    assert math.isnan(arr[r, c])
        cost = extract_tile(snap, layers.COST, tx, ty, 8)
        assert cost.dtype == np.int8
    assert (covered == 1).all()  # the tiles partition the window


def test_the_kept_distances_and_variances_are_read_only_and_fresh_for_each_window_and_sensor():
    from slopemap.core import fusion

    params = CoreParams(grid=GridParams(resolution_m=0.5, size_m=10.0))
    mapper = SlopeMapper(params)
    n, r = params.grid.cells, params.grid.resolution_m

    def fresh(ix0, iy0, sx, sy, p=params):
        d = grid.cell_distances(ix0, iy0, (n, n), r, sx, sy)
        return d, fusion.measurement_variance(d, p.fusion)

    places = [(-10, -10, 0.0, 0.0), (-10, -10, 0.0, 0.0), (-9, -10, 0.0, 0.0), (-9, -10, 1.25, -0.5),
              (-10, -10, 0.0, 0.0), (-9, -11, 1.25, -0.5), (-10, -10, 0.0, 0.0)]
    for place in places:
        distance, v_new = mapper._distance_weights(place)
        assert not distance.flags.writeable
        assert v_new.flags.writeable  # the update's own, as the kernels had it before
        for got, want in zip((distance, v_new), fresh(*place)):
            assert got.dtype == want.dtype and got.tobytes() == want.tobytes()
        mapper._keep_weights(place, distance, v_new)
        kept = mapper._weights[place]
        assert not kept[0].flags.writeable and not kept[1].flags.writeable
        assert len(mapper._weights) <= 2
    again = mapper._distance_weights(places[-1])
    assert again[0] is mapper._weights[places[-1]][0]  # kept, not computed again
    assert again[1] is not mapper._weights[places[-1]][1]  # a copy of the kept variance
    # new parameters: nothing kept from the old ones
    far = CoreParams(grid=params.grid, fusion=dataclasses.replace(params.fusion, variance_per_m=0.5))
    mapper.params = far
    assert mapper._distance_weights(places[0])[1].tobytes() == fresh(*places[0], p=far)[1].tobytes()
    assert not mapper._weights


def test_an_update_weighs_by_the_sensor_it_is_given_when_the_vehicle_stands_still():
    params = CoreParams(grid=GridParams(resolution_m=0.5, size_m=10.0))
    x, y = np.meshgrid(np.arange(-4.0, 4.0, 0.2), np.arange(-4.0, 4.0, 0.2))
    xyz = np.column_stack([x.ravel(), y.ravel(), 0.2 * x.ravel() + 0.05 * np.sin(3 * y.ravel())]).astype(np.float32)
    pose = Pose(0, (0.0, 0.0, 0.0))
    # the sensor changing under a still vehicle: as a mapper that keeps no weights maps it
    sensors = [None, (3.0, 0.0), (3.0, 0.0), None, (-2.0, 1.0)]
    one, ref = SlopeMapper(params), SlopeMapper(params)
    for sensor in sensors:
        got = one.update(xyz, None, pose, sensor)
        ref._weights.clear()
        want = ref.update(xyz, None, pose, sensor)
        for name in want.layers:
            assert got.layers[name].tobytes() == want.layers[name].tobytes(), name
