"""Per-stage tests of the instantaneous map, on tiny hand-made arrays."""

import math

import numpy as np
import pytest

from slopemap.core import stages

R = 0.5  # resolution used by the hand-made examples, m


def test_binning_takes_the_mean_height_and_roughness_per_cell():
    xyz = np.array([[0.1, 0.1, 1.0], [0.4, 0.2, 3.0], [0.6, 0.1, 5.0], [0.1, 0.9, -2.0]], np.float32)
    rough = np.array([0.2, 0.4, 0.9, 0.0], np.float32)
    b = stages.bin_points(xyz, rough, origin_ix=0, origin_iy=0, shape=(2, 2), resolution_m=R)
    np.testing.assert_allclose(b.height, [[2.0, 5.0], [-2.0, np.nan]])
    np.testing.assert_allclose(b.roughness, [[0.3, 0.9], [0.0, np.nan]], rtol=1e-6)
    np.testing.assert_array_equal(b.count, [[2, 1], [1, 0]])
    np.testing.assert_array_equal(b.valid, [[True, True], [True, False]])


def test_binning_uses_the_window_origin_and_counts_dropped_points():
    xyz = np.array([[-0.9, -0.4, 1.0],   # cell (-2, -1): the origin cell
                    [0.2, 0.2, 2.0],     # cell (0, 0): outside a 2 x 2 window at (-2, -1)
                    [np.nan, 0.0, 1.0],  # non-finite x
                    [-0.6, -0.1, np.inf],  # non-finite z inside the window
                    [-0.4, -0.4, 7.0]], np.float32)  # cell (-1, -1)
    b = stages.bin_points(xyz, None, origin_ix=-2, origin_iy=-1, shape=(2, 2), resolution_m=R)
    assert b.roughness is None
    assert b.points_nonfinite == 2
    assert b.points_outside == 1
    np.testing.assert_array_equal(b.valid, [[True, True], [False, False]])
    np.testing.assert_allclose(b.height[0], [1.0, 7.0])


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_binning_puts_a_point_just_below_a_cell_edge_in_the_lower_cell(dtype):
    # A large window, so that the flat index is large, and x one ulp below the edge of cell 8000.
    edge = dtype(8000 * R)
    below = np.nextafter(edge, dtype(0))
    xyz = np.array([[below, 4000 * R, 1.0], [edge, 4000 * R, 2.0]], dtype)
    b = stages.bin_points(xyz, None, origin_ix=0, origin_iy=0, shape=(8192, 8192), resolution_m=R)
    assert b.count[4000, 7999] == 1 and b.count[4000, 8000] == 1
    assert b.height[4000, 7999] == 1.0 and b.height[4000, 8000] == 2.0


def test_binning_respects_min_points():
    xyz = np.array([[0.1, 0.1, 1.0], [0.2, 0.2, 3.0], [0.7, 0.1, 5.0]], np.float32)
    b = stages.bin_points(xyz, None, origin_ix=0, origin_iy=0, shape=(1, 2), resolution_m=R, min_points=2)
    np.testing.assert_array_equal(b.valid, [[True, False]])
    assert math.isnan(b.height[0, 1])


def test_binning_rejects_badly_shaped_input():
    with pytest.raises(ValueError, match="xyz"):
        stages.bin_points(np.zeros((4, 2)), None, origin_ix=0, origin_iy=0, shape=(2, 2), resolution_m=R)
    with pytest.raises(ValueError, match="roughness"):
        stages.bin_points(np.zeros((4, 3)), np.zeros(3), origin_ix=0, origin_iy=0, shape=(2, 2), resolution_m=R)


def _grid(text: str) -> tuple[np.ndarray, np.ndarray]:
    """Rows of numbers, '.' for empty; first text row is row 0."""
    rows = [[np.nan if tok == "." else float(tok) for tok in line.split()] for line in text.strip().splitlines()]
    values = np.array(rows, np.float32)
    return values, np.isfinite(values)


def test_fill_left_right_interpolates_linearly_by_distance():
    v, ok = _grid("1 . . 4")
    out, valid = stages.fill_holes(v, ok, max_cells=3, passes=1)
    np.testing.assert_allclose(out, [[1, 2, 3, 4]])
    assert valid.all()


def test_fill_up_down_interpolates_along_the_column():
    v, ok = _grid("2\n.\n6")
    out, valid = stages.fill_holes(v, ok, max_cells=2, passes=1)
    np.testing.assert_allclose(out[:, 0], [2, 4, 6])
    assert valid.all()


def test_fill_with_both_pairs_weights_each_by_inverse_span():
    # Row pair spans 2 cells (1 .. 3 -> 2), column pair spans 4 cells (0 .. 40 -> 20 at the middle).
    v, ok = _grid("""
    . . 0 . .
    . . . . .
    1 . . . 3
    . . . . .
    . . 40 . .""")
    ok_row = ok.copy()
    v[2, 1], v[2, 3] = 1.0, 3.0
    ok_row[2, :] = [False, True, False, True, False]
    v[2, 0] = v[2, 4] = np.nan
    out, valid = stages.fill_holes(v, ok_row, max_cells=4, passes=1)
    # row: between (2,1)=1 and (2,3)=3 -> 2, span 2; column: between 0 and 40 -> 20, span 4.
    expected = (2.0 / 2 + 20.0 / 4) / (1 / 2 + 1 / 4)
    assert out[2, 2] == pytest.approx(expected)
    assert valid[2, 2]


def test_fill_leaves_cells_beyond_the_limit_empty():
    v, ok = _grid("1 . . . . 5")
    out, valid = stages.fill_holes(v, ok, max_cells=2, passes=2)
    assert not valid[0, 1:5].any()  # every hole has one partner more than 2 cells away
    v, ok = _grid("1 . . . 5")
    out, valid = stages.fill_holes(v, ok, max_cells=2, passes=1)
    np.testing.assert_array_equal(valid[0], [True, False, True, False, True])  # only the middle is in reach
    v, ok = _grid("1 . . 4")
    out, valid = stages.fill_holes(v, ok, max_cells=1, passes=2)
    assert not valid[0, 1:3].any()


def test_fill_refuses_a_side_its_int16_distances_cannot_hold():
    wide = np.zeros((1, 2**14), np.float32)
    with pytest.raises(ValueError, match="at most 16383 cells a side"):
        stages.fill_holes(wide, np.zeros(wide.shape, bool), max_cells=2)
    _, valid = stages.fill_holes(wide[:, 1:], np.arange(2**14 - 1)[None] % 2 == 0, max_cells=1)
    assert valid.all()  # the largest side still fills


def test_fill_needs_a_pair_not_one_side():
    v, ok = _grid("1 2 . .")
    out, valid = stages.fill_holes(v, ok, max_cells=3, passes=2)
    assert not valid[0, 2:].any()


def test_second_pass_sees_the_first_pass_fills():
    # Pass 1 fills (1, 2) from its column pair; (1, 1) has a left partner but its right one,
    # (1, 4), is 3 cells away. Pass 2 pairs (1, 1) with the new (1, 2).
    wide = np.full((3, 5), np.nan, np.float32)
    wide[0, 2], wide[2, 2] = 1.0, 3.0
    wide[1, 0] = 10.0
    wide[1, 4] = 30.0
    okw = np.isfinite(wide)
    one, valid1 = stages.fill_holes(wide, okw, max_cells=2, passes=1)
    two, valid2 = stages.fill_holes(wide, okw, max_cells=2, passes=2)
    assert valid1[1, 2] and not valid1[1, 1] and not valid1[1, 3]
    assert valid2[1, 1] and valid2[1, 3]
    # (1, 1): row pair 10 .. one[1, 2] (span 2); column has no pair.
    assert two[1, 1] == pytest.approx((10.0 + one[1, 2]) / 2.0, rel=1e-6)
    np.testing.assert_array_equal(two[valid1], one[valid1])


def test_fill_keeps_valid_cells_bit_exact_and_fills_all_channels():
    rng = np.random.default_rng(1)
    h = rng.normal(size=(6, 7)).astype(np.float32)
    ok = rng.random((6, 7)) > 0.4
    stack = np.stack([h, 2 * h])
    out, valid = stages.fill_holes(stack, ok, max_cells=3)
    np.testing.assert_array_equal(out[0][ok], h[ok])
    np.testing.assert_allclose(out[1][valid], 2 * out[0][valid], rtol=1e-6)
    assert (valid >= ok).all()


def test_fill_leaves_unfilled_cells_at_zero_and_smoothing_may_rely_on_it():
    rng = np.random.default_rng(3)
    h = rng.normal(size=(2, 9, 11)).astype(np.float32)
    ok = rng.random((9, 11)) > 0.7
    h[:, ~ok] = np.nan
    filled, valid = stages.fill_holes(h, ok, max_cells=1)
    assert (~valid).any() and (filled[:, ~valid] == 0).all()
    np.testing.assert_array_equal(stages.smooth_masked(filled, valid, invalid_is_zero=True),
                                  stages.smooth_masked(filled, valid))


def test_smoothing_averages_valid_neighbours_only():
    v, ok = _grid("""
    1 . 3
    . 100 .
    5 . 7""")
    v[1, 1] = 100.0
    ok[1, 1] = False  # an invalid cell with a large value must not leak in
    v_with = np.where(ok, v, 1e6).astype(np.float32)
    out = stages.smooth_masked(v_with, ok)
    assert out[0, 0] == pytest.approx(1.0)  # only itself among its valid neighbours
    assert math.isnan(out[1, 1])
    full = np.ones((3, 3), bool)
    plane = np.arange(9, dtype=np.float32).reshape(3, 3)
    assert stages.smooth_masked(plane, full)[1, 1] == pytest.approx(4.0)
    assert stages.smooth_masked(plane, full)[0, 0] == pytest.approx((0 + 1 + 3 + 4) / 4)


@pytest.mark.parametrize("azimuth_deg", [0, 45, 90, 135, 180, -135, -90, -45])
@pytest.mark.parametrize("slope_deg", [5.0, 16.7, 30.0])
def test_sobel_on_planes_gives_exact_slope_and_ascent_direction(azimuth_deg, slope_deg):
    r = 0.3
    rows, cols = 9, 11
    y, x = np.mgrid[0:rows, 0:cols] * r  # row = y
    az = math.radians(azimuth_deg)
    g = math.tan(math.radians(slope_deg))
    h = (g * (math.cos(az) * x + math.sin(az) * y)).astype(np.float32)
    gx, gy, ok = stages.gradient(h, np.ones_like(h, bool), r)
    slope, direction = stages.slope_and_direction(gx, gy)
    inner = ok
    np.testing.assert_allclose(np.degrees(slope[inner]), slope_deg, atol=1e-3)
    err = np.degrees(np.angle(np.exp(1j * (direction[inner] - az))))
    np.testing.assert_allclose(err, 0.0, atol=1e-3)
    assert gy[inner].mean() * math.sin(az) >= -1e-6  # dh/dy positive uphill towards +y


def test_gradient_border_and_cells_next_to_invalid_are_invalid():
    h = np.zeros((6, 6), np.float32)
    ok = np.ones((6, 6), bool)
    ok[3, 3] = False
    _, _, valid = stages.gradient(h, ok, 0.3)
    assert not valid[0].any() and not valid[-1].any() and not valid[:, 0].any() and not valid[:, -1].any()
    assert not valid[2:5, 2:5].any()  # the 3 x 3 around the hole
    assert valid[1, 1] and valid[1, 4] and valid[4, 1]
    assert stages.SOBEL_DIVISOR == 8.0


def _flat(n=9, z=1.0):
    return np.full((n, n), z, np.float32), np.ones((n, n), bool)


def test_a_cell_far_above_all_its_neighbours_is_a_spike():
    h, v = _flat()
    h[4, 4] = 1e6
    assert np.argwhere(stages.spike_cells(h, v, 0.5)).tolist() == [[4, 4]]


def test_a_cell_far_below_all_its_neighbours_is_a_spike_too():
    h, v = _flat()
    h[2, 6] = -50.0
    assert np.argwhere(stages.spike_cells(h, v, 0.5)).tolist() == [[2, 6]]


def test_a_small_bump_is_terrain_not_a_spike():
    h, v = _flat()
    h[4, 4] += 0.3
    assert not stages.spike_cells(h, v, 0.5).any()


def test_a_step_edge_has_cells_on_its_own_side_and_is_no_spike():
    h, v = _flat()
    h[:, 5:] += 2.0
    assert not stages.spike_cells(h, v, 0.5).any()


def test_a_steep_plane_is_no_spike_anywhere():
    x = np.arange(9, dtype=np.float32)
    h = np.tile(x * 0.3 * np.tan(np.radians(60.0)), (9, 1)).astype(np.float32)
    assert not stages.spike_cells(h, np.ones((9, 9), bool), 0.5).any()


def test_a_cell_with_no_observed_neighbour_is_never_a_spike():
    h, v = _flat()
    v[:] = False
    h[:] = np.nan
    v[4, 4] = True
    h[4, 4] = 1e6
    assert not stages.spike_cells(h, v, 0.5).any()


def test_unobserved_cells_do_not_count_as_neighbours():
    h, v = _flat()
    h[3:6, 3:6] = np.nan  # nothing observed
    v[3:6, 3:6] = False
    v[4, 4], h[4, 4] = True, 1e6
    assert np.argwhere(stages.spike_cells(h, v, 0.5)).tolist() == [[4, 4]]


def test_a_spike_step_of_zero_turns_the_test_off():
    h, v = _flat()
    h[4, 4] = 1e6
    assert not stages.spike_cells(h, v, 0.0).any()


def test_a_cluster_of_three_wild_cells_is_three_spikes():
    h, v = _flat()
    h[4, 4] = h[4, 5] = h[5, 4] = 1e6
    assert np.argwhere(stages.spike_cells(h, v, 0.5)).tolist() == [[4, 4], [4, 5], [5, 4]]


def test_a_block_of_four_raised_cells_is_an_object_not_a_spike():
    h, v = _flat()
    h[4:6, 4:6] += 1.5
    assert not stages.spike_cells(h, v, 0.5).any()


def test_a_wild_return_among_ground_returns_makes_its_cell_mixed():
    # Eleven ground returns and one 8 m up in one 0.5 m cell: their mean, 0.67 m up, is no surface.
    xy = np.random.default_rng(0).uniform(0.0, 0.5, (12, 2))
    z = np.zeros(12)
    z[5] = 8.0
    binned = stages.bin_points(np.column_stack([xy, z]), None, origin_ix=0, origin_iy=0, shape=(1, 1),
                               resolution_m=0.5)
    assert binned.spread_m[0, 0] == pytest.approx(np.std(z), rel=1e-6)
    assert stages.mixed_cells(binned, 0.5)[0, 0]


def test_ground_steep_within_a_cell_is_not_mixed():
    # A 60 deg face across a 0.3 m cell spreads its returns over 0.52 m: one surface.
    x = np.linspace(0.0, 0.299, 30)
    xyz = np.column_stack([x, np.full(30, 0.1), x * np.tan(np.radians(60.0))])
    binned = stages.bin_points(xyz, None, origin_ix=0, origin_iy=0, shape=(1, 1), resolution_m=0.3)
    assert not stages.mixed_cells(binned, 0.5).any()


def test_full_support_of_radius_two_is_radius_one_twice():
    rng = np.random.default_rng(3)
    for shape in [(1, 1), (2, 7), (5, 5), (9, 4), (23, 31)]:
        valid = rng.random(shape) < 0.8
        twice = stages.fully_supported(stages.fully_supported(valid))
        assert stages.fully_supported(valid, 2).tobytes() == twice.tobytes()
        # every cell of a 5 x 5 square around a kept cell is valid; none within two of the edge is kept
        ok = stages.fully_supported(np.ones(shape, bool), 2)
        assert not (ok[:2].any() or ok[-2:].any() or ok[:, :2].any() or ok[:, -2:].any())
        assert ok[2:-2, 2:-2].all()


def test_smoothing_divides_by_the_count_of_valid_neighbours_to_the_bit():
    rng = np.random.default_rng(4)
    values = rng.normal(0, 3, (2, 13, 17)).astype(np.float32)
    valid = rng.random((13, 17)) < 0.6
    values[:, ~valid] = 0.0
    out = stages.smooth_masked(values, valid, invalid_is_zero=True)
    padded = np.pad(values.astype(np.float64), ((0, 0), (1, 1), (1, 1)))
    count = np.pad(valid, 1).astype(np.float32)
    sums = sum(padded[:, 1 + dr:14 + dr, 1 + dc:18 + dc] for dr in (-1, 0, 1) for dc in (-1, 0, 1))
    n = sum(count[1 + dr:14 + dr, 1 + dc:18 + dc] for dr in (-1, 0, 1) for dc in (-1, 0, 1))
    with np.errstate(invalid="ignore", divide="ignore"):
        want = sums.astype(np.float32) * (np.float32(1) / n)
    assert np.array_equal(out[:, valid], want[:, valid])
    assert np.isnan(out[:, ~valid]).all()
