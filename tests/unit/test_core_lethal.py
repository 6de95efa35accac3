"""Lethal map: vegetation filter, morphology, cost values."""

import math

import numpy as np

from slopemap.core import layers as L
from slopemap.core import lethal
from slopemap.core.params import LethalParams

P = LethalParams()


def _fields(n=20):
    slope = np.full((n, n), math.radians(25.0), np.float32)  # all candidates
    direction = np.zeros((n, n), np.float32)  # ascent towards +x
    return slope, direction


def test_vegetation_filter_removes_an_aligned_roughness_ramp():
    slope, direction = _fields()
    candidate = slope > math.radians(P.lethal_slope_deg)
    rgrad = np.full(slope.shape, 0.5, np.float32)  # 1/m, well above the minimum
    rdir = np.full(slope.shape, math.radians(10.0), np.float32)  # nearly along the ascent
    ok = np.ones(slope.shape, bool)
    veg = lethal.vegetation_mask(candidate, direction, ok, rgrad, rdir, ok, P)
    assert veg.all()


def test_vegetation_filter_keeps_a_real_slope():
    slope, direction = _fields()
    candidate = slope > math.radians(P.lethal_slope_deg)
    ok = np.ones(slope.shape, bool)
    flat_roughness = lethal.vegetation_mask(candidate, direction, ok, np.zeros_like(slope),
                                            np.zeros_like(slope), ok, P)
    across = lethal.vegetation_mask(candidate, direction, ok, np.full_like(slope, 0.5),
                                    np.full_like(slope, math.radians(90.0)), ok, P)
    against = lethal.vegetation_mask(candidate, direction, ok, np.full_like(slope, 0.5),
                                     np.full_like(slope, math.radians(180.0)), ok, P)
    unknown_grad = lethal.vegetation_mask(candidate, direction, ok, np.full_like(slope, 0.5),
                                          np.zeros_like(slope), np.zeros_like(ok), P)
    off = lethal.vegetation_mask(candidate, direction, ok, np.full_like(slope, 0.5), np.zeros_like(slope), ok,
                                 LethalParams(vegetation_filter=False))
    for mask in (flat_roughness, across, against, unknown_grad, off):
        assert not mask.any()


def test_alignment_is_measured_across_plus_minus_pi():
    slope, _ = _fields(4)
    direction = np.full(slope.shape, math.radians(179.0), np.float32)
    rdir = np.full(slope.shape, math.radians(-179.0), np.float32)  # 2 deg apart
    ok = np.ones(slope.shape, bool)
    assert lethal.vegetation_mask(ok, direction, ok, np.full_like(slope, 0.5), rdir, ok, P).all()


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
        assert cost[0, 0] == L.UNKNOWN_COST
        assert cost[0, 2] == L.COST_LETHAL
    assert lethal.cost_layer(slope, known, lethal_mask, P)[0, 1] == L.COST_FREE
    layer = lethal.mask_layer(lethal_mask, known)
    np.testing.assert_array_equal(layer, [[255, 0, 1]])


def test_graded_cost_rises_with_slope_and_stays_below_lethal():
    slope = np.radians(np.array([[0.0, 5.0, 10.0, 16.0, 16.69]], np.float32))
    cost = lethal.cost_layer(slope, np.ones(slope.shape, bool), np.zeros(slope.shape, bool),
                             LethalParams(graded_cost=True))
    assert (np.diff(cost[0].astype(int)) >= 0).all()
    assert cost.min() >= 1 and cost.max() <= L.COST_GRADED_MAX
