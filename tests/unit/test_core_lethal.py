"""Lethal map: vegetation filter, morphology, cost values."""

import math

import numpy as np
import pytest

from slopemap.core import layers
from slopemap.core import lethal
from slopemap.core.params import LethalParams

P = LethalParams(vegetation_rule="paper")  # the paper's rule; the residual rule has its own tests below


def _vec(n, magnitude, azimuth_deg):
    a = math.radians(azimuth_deg)
    return (np.full((n, n), magnitude * math.cos(a), np.float32), np.full((n, n), magnitude * math.sin(a), np.float32))


N = 20
SLOPE_GRAD = _vec(N, math.tan(math.radians(25.0)), 0.0)  # ascent towards +x, a lethal candidate everywhere
CANDIDATE = np.ones((N, N), bool)
OK = np.ones((N, N), bool)


def test_vegetation_filter_removes_an_aligned_roughness_ramp():
    rgx, rgy = _vec(N, 0.5, 10.0)  # 1/m, well above the minimum, nearly along the ascent
    assert lethal.vegetation_mask(CANDIDATE, *SLOPE_GRAD, rgx, rgy, OK, P).all()


def test_vegetation_filter_keeps_a_real_slope():
    cases = {
        "flat roughness": (*_vec(N, 0.0, 0.0), OK, P),
        "weak roughness gradient": (*_vec(N, 0.8 * P.roughness_grad_min_per_m, 0.0), OK, P),
        "across the slope": (*_vec(N, 0.5, 90.0), OK, P),
        "against the slope": (*_vec(N, 0.5, 180.0), OK, P),
        "just outside the alignment": (*_vec(N, 0.5, P.alignment_max_deg + 1.0), OK, P),
        "unknown roughness gradient": (*_vec(N, 0.5, 0.0), ~OK, P),
        "filter off": (*_vec(N, 0.5, 0.0), OK, LethalParams(vegetation_filter=False)),
    }
    for name, (rgx, rgy, valid, params) in cases.items():
        assert not lethal.vegetation_mask(CANDIDATE, *SLOPE_GRAD, rgx, rgy, valid, params).any(), name
    # Non-candidates are never vegetation.
    rgx, rgy = _vec(N, 0.5, 0.0)
    assert not lethal.vegetation_mask(~CANDIDATE, *SLOPE_GRAD, rgx, rgy, OK, P).any()


def test_alignment_is_measured_across_plus_minus_pi():
    gx, gy = _vec(4, 0.5, 179.0)
    rgx, rgy = _vec(4, 0.5, -179.0)  # 2 deg apart
    ok = np.ones((4, 4), bool)
    assert lethal.vegetation_mask(ok, gx, gy, rgx, rgy, ok, P).all()
    rgx, rgy = _vec(4, 0.5, P.alignment_max_deg + 179.0 - 1.0)  # just inside the limit
    assert lethal.vegetation_mask(ok, gx, gy, rgx, rgy, ok, P).all()


R = LethalParams()  # the default: the residual rule, k = 1 m of vegetation per unit of roughness


def test_the_residual_rule_keeps_vegetation_growing_up_a_real_lethal_slope():
    # Ground at 25 deg, canopy rising 0.3 m per m up it: the roughness climbs 0.3 per m with it.
    ground = math.tan(math.radians(25.0))
    apparent = _vec(N, ground + 0.3, 0.0)
    rgx, rgy = _vec(N, 0.3, 0.0)
    assert lethal.vegetation_mask(CANDIDATE, *apparent, rgx, rgy, OK, P).all()  # the paper frees it
    assert not lethal.vegetation_mask(CANDIDATE, *apparent, rgx, rgy, OK, R).any()  # 25 deg stays


def test_the_residual_rule_still_removes_vegetation_on_flat_ground():
    apparent = _vec(N, 0.45, 30.0)  # a 24 deg false slope, all of it canopy
    rgx, rgy = _vec(N, 0.45, 35.0)
    assert lethal.vegetation_mask(CANDIDATE, *apparent, rgx, rgy, OK, R).all()
    # ...but with k too small to explain the rise, the slope left is lethal and the cell is kept
    small_k = LethalParams(vegetation_height_per_roughness_m=0.2)
    assert not lethal.vegetation_mask(CANDIDATE, *apparent, rgx, rgy, OK, small_k).any()


def test_a_slope_removed_as_vegetation_costs_the_vegetation_cost_never_free():
    slope = np.radians(np.array([[20.0, 20.0, 5.0]], np.float32))
    known = np.ones(slope.shape, bool)
    vegetation = np.array([[True, False, False]])
    cost = lethal.cost_layer(slope, known, np.zeros(slope.shape, bool), R, vegetation)
    assert cost.tolist() == [[R.vegetation_cost, layers.COST_FREE, layers.COST_FREE]]
    paper = LethalParams(vegetation_cost=0)
    assert lethal.cost_layer(slope, known, np.zeros(slope.shape, bool), paper, vegetation)[0, 0] == layers.COST_FREE
    graded = LethalParams(graded_cost=True, vegetation_cost=10)  # graded slope cost above 10 wins
    assert lethal.cost_layer(slope, known, np.zeros(slope.shape, bool), graded, vegetation)[0, 0] > 10


def test_bad_vegetation_settings_name_the_field():
    for kw, field in (({"vegetation_rule": "guess"}, "vegetation_rule"), ({"vegetation_cost": 100}, "vegetation_cost"),
                      ({"vegetation_height_per_roughness_m": -1.0}, "vegetation_height_per_roughness_m")):
        with pytest.raises(ValueError, match=field):
            LethalParams(**kw)


def test_opening_removes_specks_smaller_than_the_kernel_and_keeps_large_areas():
    mask = np.zeros((40, 40), bool)
    mask[5, 5] = True  # a speck
    mask[20:23, 2:4] = True  # 3 x 2, smaller than 5 x 5
    mask[10:30, 15:35] = True  # a large lethal area
    out = lethal.open_close(mask, 5)
    assert not out[5, 5] and not out[20:23, 2:4].any()
    assert out[10:30, 15:35].all()
    assert out.sum() == 20 * 20


def test_closing_fills_gaps_narrower_than_the_kernel():
    mask = np.zeros((30, 30), bool)
    mask[5:25, 5:14] = True
    mask[5:25, 16:25] = True  # a 2-cell gap
    out = lethal.open_close(mask, 5)
    assert out[5:25, 14:16].all()


def test_a_lethal_strip_against_unseen_ground_keeps_its_cells_when_unknown_counts_as_lethal():
    mask = np.zeros((30, 30), bool)
    mask[5:25, 10:13] = True  # a 3-cell strip of crest, narrower than the 5 x 5 kernel...
    unknown = np.zeros((30, 30), bool)
    unknown[:, 13:] = True  # ...whose far side the sensor has not seen
    assert not lethal.open_close(mask, 5)[5:25, 10:13].any()  # the paper's opening erodes it all
    out = lethal.open_close(mask, 5, unknown)
    assert out[5:25, 10:13].all()
    assert not out[unknown].any()  # and it never spreads into the unseen cells


def test_counting_unknown_as_lethal_still_removes_specks_in_the_open_and_against_unseen_ground():
    mask = np.zeros((30, 30), bool)
    mask[5, 5] = True  # in the open
    mask[15:17, 26:28] = True  # 2 x 2 against the unseen cells: shorter along them than the kernel
    mask[2:8, 26:28] = True  # 6 x 2 along them: the edge of something the sensor has not seen whole
    unknown = np.zeros((30, 30), bool)
    unknown[:, 28:] = True
    out = lethal.open_close(mask, 5, unknown)
    assert not out[5, 5] and not out[15:17, 26:28].any() and out[2:8, 26:28].all()


def test_kernel_is_about_the_vehicle_size_and_odd():
    assert LethalParams(vehicle_size_m=1.5).kernel_cells(0.3) == 5
    assert LethalParams(vehicle_size_m=1.2).kernel_cells(0.3) == 5  # 4 rounded up to odd
    assert LethalParams(vehicle_size_m=0.0).kernel_cells(0.3) == 1


def test_unknown_is_never_free():
    slope = np.array([[np.nan, 0.0, math.radians(30)]], np.float32)
    known = np.isfinite(slope)
    lethal_mask = np.array([[False, False, True]])
    for params in (P, LethalParams(graded_cost=True)):
        cost = lethal.cost_layer(slope, known, lethal_mask, params)
        assert cost.dtype == np.int8
        assert cost[0, 0] == layers.UNKNOWN_COST
        assert cost[0, 2] == layers.COST_LETHAL
    assert lethal.cost_layer(slope, known, lethal_mask, P)[0, 1] == layers.COST_FREE
    layer = lethal.mask_layer(lethal_mask, known)
    np.testing.assert_array_equal(layer, [[255, 0, 1]])


def test_graded_cost_rises_with_slope_and_stays_below_lethal():
    slope = np.radians(np.array([[0.0, 5.0, 10.0, 16.0, 16.69]], np.float32))
    cost = lethal.cost_layer(slope, np.ones(slope.shape, bool), np.zeros(slope.shape, bool),
                             LethalParams(graded_cost=True))
    assert (np.diff(cost[0].astype(int)) >= 0).all()
    assert cost.min() >= 1 and cost.max() <= layers.COST_GRADED_MAX


@pytest.mark.parametrize("open_unknown", [True, False])
@pytest.mark.parametrize("vehicle_size_m", [0.1, 1.5])
def test_a_map_without_lethal_candidates_gives_what_the_filter_and_morphology_give(open_unknown, vehicle_size_m):
    from slopemap.core import assemble
    from slopemap.core.fuse import Roughness, Slope

    rng = np.random.default_rng(5)
    shape = (21, 17)
    known = rng.random(shape) < 0.7
    slope_rad = np.where(known, rng.uniform(0, math.radians(16), shape), np.nan).astype(np.float32)
    grad = rng.normal(0, 0.1, shape).astype(np.float32)
    slope = Slope(slope_rad, slope_rad, slope_rad, slope_rad, known, grad, grad, known)
    rough = Roughness(slope_rad, slope_rad, known, grad, grad, known, slope_rad)
    for graded in (False, True):
        lp = LethalParams(open_unknown_as_lethal=open_unknown, vehicle_size_m=vehicle_size_m, graded_cost=graded)
        got = assemble.lethal_map(slope, rough, lp, 0.3)
        # the general path, step by step
        candidate = known & (slope_rad > math.radians(lp.lethal_slope_deg))
        assert not candidate.any()
        vegetation = lethal.vegetation_mask(candidate, grad, grad, grad, grad, known, lp)
        mask = lethal.open_close(candidate & ~vegetation, lp.kernel_cells(0.3), ~known if open_unknown else None) & known
        cost = lethal.cost_layer(slope_rad, known, mask, lp, vegetation)
        for a, b in ((got.mask, mask), (got.vegetation, vegetation), (got.cost, cost)):
            assert a.dtype == b.dtype and a.tobytes() == b.tobytes()
