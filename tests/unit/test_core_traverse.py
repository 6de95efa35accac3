"""What a vehicle may do on a cell: blocked headings and the speed limit (core.traverse)."""

import dataclasses
import math

import cv2
import numpy as np
import pytest

from slopemap.core import layers, lethal, traverse
from slopemap.core.mapper import SlopeMapper
from slopemap.core.params import CoreParams, FusionParams, GridParams, LethalParams, TraverseParams
from slopemap.core.pose import Pose
from slopemap_lab.sim.scenes import plane

P = TraverseParams()
SLOPES_DEG = (0.0, 5.0, 10.0, 14.0, 16.0, 20.0, 24.0, 26.0, 30.0, 35.0)
AZIMUTHS_DEG = (-170.0, -90.0, -33.0, 0.0, 45.0, 100.0, 180.0)
#: The defaults, and asymmetric limits so that climbing and descending are told apart.
LIMITS = (P, TraverseParams(max_pitch_up_deg=12.0, max_pitch_down_deg=28.0, max_roll_deg=8.0, heading_bins=6))


def _closed_form(slope_deg, azimuth_deg, params, margin_deg):
    """Per bin: exceeds (bool) and near (within ``margin_deg`` of a limit, not tested); from the angles."""
    t, a = math.radians(slope_deg), math.radians(azimuth_deg)
    exceeds, near = [], []
    for k in range(params.heading_bins):
        delta = 2.0 * math.pi * k / params.heading_bins - a
        pitch = math.degrees(math.atan(math.tan(t) * math.cos(delta)))
        roll = math.degrees(math.atan(math.tan(t) * math.sin(delta)))
        exceeds.append(pitch > params.max_pitch_up_deg or -pitch > params.max_pitch_down_deg
                       or abs(roll) > params.max_roll_deg)
        near.append(min(abs(pitch - params.max_pitch_up_deg), abs(-pitch - params.max_pitch_down_deg),
                        abs(abs(roll) - params.max_roll_deg)) < margin_deg)
    return np.array(exceeds), np.array(near)


def _bits(value, n):
    return np.array([(int(value) >> k) & 1 == 1 for k in range(n)])


def _plane_inputs(slope_deg, azimuth_deg, shape=(9, 9)):
    g, a = math.tan(math.radians(slope_deg)), math.radians(azimuth_deg)
    gx = np.full(shape, g * math.cos(a), np.float32)
    gy = np.full(shape, g * math.sin(a), np.float32)
    slope = np.arctan(np.hypot(gx, gy)).astype(np.float32)
    return gx, gy, slope


def _blocked(gx, gy, slope, known=None, dir_known=None, lethal_mask=None, params=P, kernel_cells=3):
    known = np.isfinite(slope) if known is None else known
    ascent = traverse.Ascent(gx, gy, slope, known, known if dir_known is None else dir_known)
    return traverse.headings_blocked(ascent, np.zeros(slope.shape, bool) if lethal_mask is None else lethal_mask,
                                     params, kernel_cells)


# --- headings: the closed form ---------------------------------------------------------------


@pytest.mark.parametrize("params", LIMITS, ids=["defaults", "asymmetric, 6 bins"])
@pytest.mark.parametrize("slope_deg", SLOPES_DEG)
def test_every_bin_on_a_plane_matches_the_closed_form_pitch_and_roll(slope_deg, params):
    for azimuth_deg in AZIMUTHS_DEG:
        blocked = _blocked(*_plane_inputs(slope_deg, azimuth_deg), params=params)
        assert (blocked == blocked[0, 0]).all()  # a plane: the same everywhere, edges included
        exceeds, near = _closed_form(slope_deg, azimuth_deg, params, 1e-6)
        got = _bits(blocked[0, 0], params.heading_bins)
        np.testing.assert_array_equal(got[~near], exceeds[~near], err_msg=f"{slope_deg} deg towards {azimuth_deg}")
        assert int(blocked[0, 0]) >> params.heading_bins == 0


def test_a_heading_exactly_at_a_limit_is_not_blocked():
    # Ascent along +x at exactly the pitch-up limit: heading 0 climbs at the limit, not over it.
    g = np.float32(math.tan(math.radians(P.max_pitch_up_deg)))
    gx, gy = np.full((3, 3), g, np.float32), np.zeros((3, 3), np.float32)
    blocked = _blocked(gx, gy, np.full((3, 3), math.radians(P.max_pitch_up_deg), np.float32), kernel_cells=1)
    assert not _bits(blocked[1, 1], 16)[0]


def _plane_cloud(slope_deg, azimuth_deg, half_m=8.0, spacing_m=0.1):
    """A dense lattice of points on the analytic plane, about 9 a cell."""
    g = np.arange(-half_m, half_m, spacing_m) + spacing_m / 2
    x, y = (a.ravel() for a in np.meshgrid(g, g))
    return np.column_stack([x, y, plane(slope_deg, azimuth_deg).ground(x, y)])


def _interior(known, kernel_cells):
    """Known cells at least a kernel away from any unknown cell or the map edge."""
    pad = np.pad(known, 1, constant_values=False).astype(np.uint8)
    kernel = np.ones((2 * kernel_cells + 1, 2 * kernel_cells + 1), np.uint8)
    return cv2.erode(pad, kernel, borderValue=0)[1:-1, 1:-1].astype(bool)


#: A 45 x 45 window at 0.3 m; lethal only beyond every tested slope, so the bits come from the limits.
MAPPED = CoreParams(grid=GridParams(resolution_m=0.3, size_m=13.5), lethal=LethalParams(lethal_slope_deg=60.0))


@pytest.mark.parametrize("slope_deg", SLOPES_DEG)
def test_the_mapper_blocks_the_closed_form_headings_on_a_plane(slope_deg):
    for azimuth_deg in AZIMUTHS_DEG:
        snap = SlopeMapper(MAPPED).update(_plane_cloud(slope_deg, azimuth_deg), None, Pose(0, (0.0, 0.0, 0.0)))
        blocked = snap.layers[layers.HEADINGS_BLOCKED]
        inside = _interior(np.isfinite(snap.layers[layers.SLOPE]), MAPPED.lethal.kernel_cells(0.3))
        assert inside.sum() > 500
        # The fused slope is a little off the plane's; bins within 1 deg of a limit are not tested.
        exceeds, near = _closed_form(slope_deg, azimuth_deg, MAPPED.traverse, 1.0)
        for value in np.unique(blocked[inside]):
            got = _bits(value, 16)
            np.testing.assert_array_equal(got[~near], exceeds[~near], err_msg=f"{slope_deg} deg towards {azimuth_deg}")


def test_a_plane_steeper_than_the_lethal_slope_blocks_every_heading():
    params = dataclasses.replace(MAPPED, lethal=LethalParams())
    snap = SlopeMapper(params).update(_plane_cloud(20.0, 30.0), None, Pose(0, (0.0, 0.0, 0.0)))
    known = np.isfinite(snap.layers[layers.SLOPE])
    lethal_cells = snap.layers[layers.LETHAL] == 1
    assert lethal_cells.sum() > 500
    assert (snap.layers[layers.HEADINGS_BLOCKED][lethal_cells] == 0xFFFF).all()
    assert (snap.layers[layers.HEADINGS_BLOCKED][~known] == layers.UNKNOWN_U16).all()


# --- headings: morphology, lethal, unknown ---------------------------------------------------

#: Ascent along +x at 20 deg: over the 15 deg roll limit across the slope, under both pitch limits.
STEEP = math.tan(math.radians(20.0))


def _patchwork(shape=(16, 16)):
    gx = np.zeros(shape, np.float32)
    gy = np.zeros(shape, np.float32)
    return gx, gy


def _slope_of(gx, gy):
    return np.arctan(np.hypot(gx, gy)).astype(np.float32)


def test_a_single_exceeding_cell_is_cleared_and_a_one_cell_gap_is_filled():
    gx, gy = _patchwork()
    gx[2, 2] = STEEP  # a speck
    gx[6:13, 5:12] = STEEP  # a 7 x 7 patch ...
    gx[9, 8] = 0.0  # ... with a flat cell in its middle
    blocked = _blocked(gx, gy, _slope_of(gx, gy), kernel_cells=3)
    patch_bits = _bits(blocked[7, 6], 16)
    np.testing.assert_array_equal(patch_bits, _closed_form(20.0, 0.0, P, 0.0)[0])
    assert patch_bits.any() and not patch_bits.all()
    assert blocked[2, 2] == 0
    assert blocked[9, 8] == blocked[7, 6]  # the gap takes the patch's headings
    assert (blocked[6:13, 5:12] == blocked[7, 6]).all()
    assert blocked[0, 15] == 0 and blocked[15, 0] == 0
    # Without morphology the speck stays and the gap stays open.
    raw = _blocked(gx, gy, _slope_of(gx, gy), kernel_cells=1)
    assert raw[2, 2] == blocked[7, 6] and raw[9, 8] == 0


def test_each_heading_is_opened_and_closed_on_its_own():
    # Two patches of one size that exceed in different bins, side by side: neither fills the
    # other's bins, though each bin has as many raw cells as any other.
    gx, gy = _patchwork((12, 20))
    gx[2:10, 2:9] = STEEP  # roll limit across x
    gy[2:10, 10:17] = STEEP  # roll limit across y
    blocked = _blocked(gx, gy, _slope_of(gx, gy), kernel_cells=3)
    left, right = blocked[5, 4], blocked[5, 14]
    np.testing.assert_array_equal(_bits(left, 16), _closed_form(20.0, 0.0, P, 0.0)[0])
    np.testing.assert_array_equal(_bits(right, 16), _closed_form(20.0, 90.0, P, 0.0)[0])
    assert left & right == 0  # they share no blocked heading here


@pytest.mark.parametrize("heading_bins", [4, 16])
def test_lethal_cells_block_every_heading_unknown_cells_stay_unknown_and_high_bits_are_clear(heading_bins):
    params = TraverseParams(heading_bins=heading_bins)
    gx, gy, slope = _plane_inputs(20.0, 60.0, (10, 10))
    known = np.ones((10, 10), bool)
    known[0, :] = False
    slope[~known] = np.nan
    lethal_mask = np.zeros((10, 10), bool)
    lethal_mask[4:6, 4:6] = True
    blocked = _blocked(gx, gy, slope, known=known, lethal_mask=lethal_mask, params=params)
    all_bits = (1 << heading_bins) - 1
    assert blocked.dtype == np.uint16 and blocked.shape == (10, 10)
    assert (blocked[lethal_mask] == all_bits).all()
    assert (blocked[~known] == layers.UNKNOWN_U16).all()
    assert (blocked[known] >> heading_bins == 0).all()
    assert (blocked[known & ~lethal_mask] != 0).all()  # 20 deg: over the roll limit somewhere
    flat = _blocked(*_plane_inputs(0.0, 0.0, (10, 10)), known=known, lethal_mask=lethal_mask, params=params)
    assert (flat[known & ~lethal_mask] == 0).all()
    assert (flat[lethal_mask] == all_bits).all() and (flat[~known] == layers.UNKNOWN_U16).all()


def test_a_steep_cell_without_a_direction_blocks_every_heading():
    # Paper fusion: the slope is known, the direction not, and the gradient reads 0 there.
    gx, gy = _patchwork((6, 6))
    slope = np.full((6, 6), math.radians(16.0), np.float32)  # over the 15 deg roll limit
    slope[:, 3:] = math.radians(14.0)  # under every limit
    no_direction = np.zeros((6, 6), bool)
    blocked = _blocked(gx, gy, slope, dir_known=no_direction, kernel_cells=1)
    assert (blocked[:, :3] == 0xFFFF).all()
    assert (blocked[:, 3:] == 0).all()
    # With its direction known, the same cell is judged heading by heading (here: a flat gradient).
    assert (_blocked(gx, gy, slope, kernel_cells=1) == 0).all()


def test_the_paper_fusion_blocks_every_heading_where_it_has_no_direction():
    # A 12 deg plane: no heading over a limit, but directions are only fused from 30 deg up.
    fusion = FusionParams(slope_fusion="paper", direction_min_slope_deg=30.0)
    limits = TraverseParams(max_roll_deg=10.0)
    params = dataclasses.replace(MAPPED, fusion=fusion, traverse=limits)
    snap = SlopeMapper(params).update(_plane_cloud(12.0, 45.0), None, Pose(0, (0.0, 0.0, 0.0)))
    known = np.isfinite(snap.layers[layers.SLOPE])
    assert known.sum() > 500
    assert (snap.layers[layers.HEADINGS_BLOCKED][known] == 0xFFFF).all()
    with_direction = dataclasses.replace(params, fusion=FusionParams(slope_fusion="paper"))
    snap = SlopeMapper(with_direction).update(_plane_cloud(12.0, 45.0), None, Pose(0, (0.0, 0.0, 0.0)))
    inside = _interior(np.isfinite(snap.layers[layers.SLOPE]), 5)
    exceeds, near = _closed_form(12.0, 45.0, limits, 1.0)
    for value in np.unique(snap.layers[layers.HEADINGS_BLOCKED][inside]):
        np.testing.assert_array_equal(_bits(value, 16)[~near], exceeds[~near])


# --- headings: the shortcuts equal the plain computation -------------------------------------


def _random_mask(rng, shape, density, blobs):
    if not blobs:
        return rng.random(shape) < density
    seeds = (rng.random(shape) < density / 20).astype(np.uint8)
    return cv2.dilate(seeds, np.ones((5, 5), np.uint8)).astype(bool) ^ (rng.random(shape) < 0.03)


@pytest.mark.parametrize("kernel_cells", [1, 3, 5, 7, 15])
def test_the_cropped_open_close_equals_the_full_image_one_on_random_masks(kernel_cells):
    rng = np.random.default_rng(kernel_cells)
    for trial in range(40):
        shape = (int(rng.integers(1, 60)), int(rng.integers(1, 60)))
        mask = _random_mask(rng, shape, float(rng.choice([0.01, 0.1, 0.5, 0.9, 1.0])), blobs=trial % 2 == 1)
        expected = lethal.open_close(mask, kernel_cells)
        hit = traverse.open_close_cells(np.flatnonzero(mask), shape, kernel_cells)
        got = np.zeros(shape, bool)
        if hit is not None:
            rows, cols, cleaned = hit
            got[rows, cols] = cleaned
        np.testing.assert_array_equal(got, expected, err_msg=f"trial {trial}, {shape}")


def _reference_headings(gx, gy, slope, known, dir_known, lethal_mask, params, kernel_cells):
    """The definition, plainly: every cell tested, every bin opened and closed on the whole image."""
    n = params.heading_bins
    exceeds = traverse.exceeding(gx.ravel(), gy.ravel(), params).reshape(n, *gx.shape)
    t_min = min(traverse.tangent_limits(params))
    with np.errstate(invalid="ignore"):
        guess = known & ~dir_known & (np.tan(slope) > np.float32(t_min))
    out = np.zeros(gx.shape, np.uint16)
    for k in range(n):
        raw = (exceeds[k] | guess) & known & ~lethal_mask
        blocked = (lethal.open_close(raw, kernel_cells) & known) | lethal_mask
        out |= blocked.astype(np.uint16) << k
    out[~known] = layers.UNKNOWN_U16
    return out


@pytest.mark.parametrize("kernel_cells", [1, 3, 5, 9])
@pytest.mark.parametrize("steepness", [0.1, 0.3, 0.6], ids=["sparse", "mixed", "dense"])
def test_headings_blocked_equals_the_plain_definition_on_random_terrain(kernel_cells, steepness):
    rng = np.random.default_rng(int(steepness * 10) + kernel_cells)
    for trial in range(6):
        shape = (int(rng.integers(20, 90)), int(rng.integers(20, 90)))
        # Smooth random gradients, so exceeding cells come as blobs as well as specks.
        gx = cv2.GaussianBlur(rng.normal(0, 1, shape).astype(np.float32), (0, 0), 2.0) * 6 * steepness
        gy = cv2.GaussianBlur(rng.normal(0, 1, shape).astype(np.float32), (0, 0), 2.0) * 6 * steepness
        known = _random_mask(rng, shape, 0.9, blobs=False) | (rng.random() < 0.3)
        dir_known = known & (rng.random(shape) < 0.9)  # some cells without a direction, as in paper fusion
        gx[~dir_known], gy[~dir_known] = 0.0, 0.0
        slope = np.where(known, np.arctan(np.hypot(gx, gy)), np.nan).astype(np.float32)
        slope[known & ~dir_known] = rng.uniform(0.0, 0.5, np.count_nonzero(known & ~dir_known))
        lethal_mask = known & (slope > math.radians(25.0)) & (rng.random(shape) < 0.5)
        params = TraverseParams(heading_bins=int(rng.choice([1, 5, 8, 16])))
        args = (gx, gy, slope, known, dir_known, lethal_mask, params, kernel_cells)
        got = traverse.headings_blocked(traverse.Ascent(gx, gy, slope, known, dir_known), lethal_mask, params,
                                        kernel_cells)
        np.testing.assert_array_equal(got, _reference_headings(*args), err_msg=f"trial {trial}")


# --- speed limit -----------------------------------------------------------------------------

TABLE = TraverseParams(speed_table=((5.0, 4.0), (10.0, 2.0), (20.0, 1.0)))


def _speed(slopes_deg, params=TABLE, known=None, lethal_mask=None, roughness=None, roughness_known=None):
    slope = np.radians(np.asarray(slopes_deg, np.float64)).astype(np.float32)[None, :]
    known = np.isfinite(slope) if known is None else np.asarray(known)[None, :]
    lethal_mask = np.zeros(slope.shape, bool) if lethal_mask is None else np.asarray(lethal_mask)[None, :]
    if roughness is not None:
        roughness = np.asarray(roughness, np.float32)[None, :]
        roughness_known = np.isfinite(roughness) if roughness_known is None else np.asarray(roughness_known)[None, :]
    out = traverse.speed_limit(slope, known, lethal_mask, roughness, roughness_known, params)
    assert out.dtype == np.float32 and out.shape == slope.shape
    return out[0]


def test_the_speed_table_is_interpolated_linearly_and_held_beyond_its_ends():
    got = _speed([0.0, 4.9, 5.0, 7.5, 10.0, 15.0, 20.0, 25.0, 89.0])
    np.testing.assert_allclose(got, [4.0, 4.0, 4.0, 3.0, 2.0, 1.5, 1.0, 1.0, 1.0], rtol=1e-5)


def test_the_speed_table_agrees_with_np_interp_between_its_points():
    slopes = np.linspace(0.0, 30.0, 301)
    expected = np.interp(slopes, [5.0, 10.0, 20.0], [4.0, 2.0, 1.0])
    np.testing.assert_allclose(_speed(slopes), expected, rtol=1e-5)
    default = np.interp(slopes, [0.0, 10.0, 16.7], [5.0, 2.5, 1.0])
    np.testing.assert_allclose(_speed(slopes, P), default, rtol=1e-5)


def test_a_single_point_table_is_one_speed_everywhere():
    got = _speed([0.0, 10.0, 45.0], TraverseParams(speed_table=((8.0, 3.0),)))
    np.testing.assert_array_equal(got, [3.0, 3.0, 3.0])


def test_a_table_falling_to_zero_never_goes_below_zero():
    got = _speed([0.0, 7.0, 10.0, 30.0], TraverseParams(speed_table=((0.0, 3.0), (10.0, 0.0))))
    np.testing.assert_allclose(got, [3.0, 0.9, 0.0, 0.0], atol=1e-6)
    # This one's float32 sum of ramps rounds to -2e-7 past its end.
    got = _speed([1.0, 3.0, 8.0, 60.0], TraverseParams(speed_table=((2.5, 1.0), (3.0, 0.0))))
    assert got[0] == pytest.approx(1.0) and (got[1:] == 0.0).all()


def test_lethal_cells_get_zero_and_unknown_cells_nan():
    got = _speed([12.0, 12.0, np.nan], known=[True, True, False], lethal_mask=[False, True, False])
    assert got[0] == pytest.approx(1.8, rel=1e-5) and got[1] == 0.0 and math.isnan(got[2])


def test_the_speed_is_capped_at_max_speed():
    capped = dataclasses.replace(TABLE, max_speed_mps=2.5)
    np.testing.assert_allclose(_speed([0.0, 7.5, 15.0], capped), [2.5, 2.5, 1.5], rtol=1e-5)
    # None: the table's first speed, so a table rising from its first point is capped there.
    rising = TraverseParams(speed_table=((0.0, 2.0), (10.0, 4.0)))
    assert rising.max_speed() == 2.0
    np.testing.assert_allclose(_speed([0.0, 5.0], rising), [2.0, 2.0])


def test_roughness_derates_the_speed_where_it_is_known_and_clamps_at_zero():
    params = dataclasses.replace(TABLE, roughness_speed_gain=2.0)
    got = _speed([7.5] * 5, params, roughness=[0.0, 0.25, 0.5, 0.8, np.nan])
    np.testing.assert_allclose(got, [3.0, 1.5, 0.0, 0.0, 3.0], atol=1e-6)  # 3 * max(0, 1 - 2 r); unknown: 3
    # A roughness known to the caller's mask only; no roughness at all; and a gain of 0.
    got = _speed([7.5, 7.5], params, roughness=[0.25, 0.25], roughness_known=[True, False])
    np.testing.assert_allclose(got, [1.5, 3.0], rtol=1e-6)
    np.testing.assert_allclose(_speed([7.5], params), [3.0], rtol=1e-6)
    np.testing.assert_allclose(_speed([7.5], TABLE, roughness=[0.25]), [3.0], rtol=1e-6)


# --- the mapper --------------------------------------------------------------------------------


def _clouds():
    """16 deg (over the roll limit, not lethal) steepening to 35 deg (lethal) past x = 1 m; noisy, rough."""
    rng = np.random.default_rng(3)
    for step in range(4):
        x0 = 0.4 * step
        g = np.arange(-8.0, 8.0, 0.15) + 0.075
        x, y = (a.ravel() for a in np.meshgrid(g + x0, g))
        z = np.maximum(math.tan(math.radians(16.0)) * x, math.tan(math.radians(35.0)) * (x - 1.0) + 0.29)
        z += rng.normal(0.0, 0.01, x.size)
        yield np.column_stack([x, y, z]), rng.random(x.size), Pose(step, (x0, 0.0, 0.0))


@pytest.mark.parametrize("slope_fusion", ["vector", "paper"])
def test_disabling_traverse_removes_its_layers_and_changes_no_other_bit(slope_fusion):
    on = dataclasses.replace(MAPPED, lethal=LethalParams(), fusion=FusionParams(slope_fusion=slope_fusion))
    off = dataclasses.replace(on, traverse=TraverseParams(enabled=False))
    with_traverse, without = SlopeMapper(on), SlopeMapper(off)
    for xyz, rough, pose in _clouds():
        a, b = with_traverse.update(xyz, rough, pose), without.update(xyz, rough, pose)
        assert list(a.layers) == [name for name in layers.ALL if name not in layers.OBSTACLES]  # obstacles off
        assert list(b.layers) == [name for name in layers.ALL if name not in layers.TRAVERSE + layers.OBSTACLES]
        for name in b.layers:
            assert a.layers[name].tobytes() == b.layers[name].tobytes(), name
        for name in layers.TRAVERSE:
            assert a.layers[name].dtype == layers.DTYPE[name] and not a.layers[name].flags.writeable
        known = np.isfinite(a.layers[layers.SLOPE])
        np.testing.assert_array_equal(layers.is_known(layers.SPEED_LIMIT, a.layers[layers.SPEED_LIMIT]), known)
        lethal_cells = a.layers[layers.LETHAL] == 1
        assert (a.layers[layers.SPEED_LIMIT][lethal_cells] == 0).all()
        assert (a.layers[layers.HEADINGS_BLOCKED][lethal_cells | ~known] == 0xFFFF).all()
    assert lethal_cells.any() and (known & ~lethal_cells & (a.layers[layers.HEADINGS_BLOCKED] != 0)).any()
