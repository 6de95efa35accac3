"""Passes over the grid as compiled loops (numba), bit for bit the numpy and OpenCV path's: the
spike test's candidates (:func:`slopemap.core.stages.spike_candidates`, around OpenCV's own
dilation and erosion), the roughness gradient's norm (:func:`slopemap.core.stages.gradient_norm`),
the cost layer (:func:`slopemap.core.lethal.cost_layer`) and the cells the traverse layers' test
starts from (:func:`slopemap.core.traverse.heading_cells`).

Each reference makes several full-grid passes (a temporary per operation, on a map larger than the
caches); each loop here reads its inputs once and writes its output once, with the same float32
operations in the same order per cell.
"""

from __future__ import annotations

import math

import cv2
import numba
import numpy as np

from slopemap.compiled import cache
from slopemap.core import layers
from slopemap.core.params import LethalParams


@numba.njit(cache=cache.ON_DISK, nogil=True, error_model="numpy")
def _without_nan(h, for_max, for_min):  # pragma: no cover - compiled
    """``fmax(h, -inf)`` and ``fmin(h, inf)`` in one pass: NaN becomes the value no extreme picks."""
    for k in range(h.shape[0]):
        v = h[k]
        nan = np.isnan(v)
        for_max[k] = np.float32(-np.inf) if nan else v
        for_min[k] = np.float32(np.inf) if nan else v


@numba.njit(cache=cache.ON_DISK, nogil=True, error_model="numpy")
def _steps_out(h, valid, top, bottom, step, out):  # pragma: no cover - compiled
    """valid & (h - bottom > step | top - h > step), each difference rounded in float32."""
    for k in range(h.shape[0]):
        v = h[k]
        out[k] = valid[k] & ((v - bottom[k] > step) | (top[k] - v > step))


def spike_candidates(height: np.ndarray, valid: np.ndarray, max_step_m: float, radius_cells: int = 2) -> np.ndarray:
    """:func:`slopemap.core.stages.spike_candidates`, compiled: same arguments, same result to the bit.
    The extremes are OpenCV's, on the same inputs; the passes before and after them are one each."""
    h = np.ascontiguousarray(height, np.float32)
    shape = h.shape
    side = 2 * radius_cells + 1
    square = np.ones((side, side), np.uint8)
    for_max, for_min = np.empty(shape, np.float32), np.empty(shape, np.float32)
    _without_nan(h.reshape(-1), for_max.reshape(-1), for_min.reshape(-1))
    top, bottom = cv2.dilate(for_max, square, dst=for_max), cv2.erode(for_min, square, dst=for_min)
    out = np.empty(shape, bool)
    # the step in float32, as numpy compares a float32 array with a Python float
    _steps_out(h.reshape(-1), np.ascontiguousarray(valid, bool).reshape(-1), top.reshape(-1), bottom.reshape(-1),
               np.float32(max_step_m), out.reshape(-1))
    return out


@numba.njit(cache=cache.ON_DISK, nogil=True, error_model="numpy")
def _norm_where(gx, gy, valid, out):  # pragma: no cover - compiled
    """|g| (a product, a product, a sum and a square root, each rounded in float32 as OpenCV
    rounds it) where ``valid``, NaN elsewhere."""
    for k in range(gx.shape[0]):
        x, y = gx[k], gy[k]
        norm = np.sqrt(x * x + y * y)
        out[k] = norm if valid[k] else np.float32(np.nan)


def gradient_norm(gx: np.ndarray, gy: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """:func:`slopemap.core.stages.gradient_norm`, compiled: same arguments, same result to the bit."""
    shape = np.shape(gx)
    f_x, f_y = (np.ascontiguousarray(a, np.float32).reshape(-1) for a in (gx, gy))
    out = np.empty(f_x.shape, np.float32)
    _norm_where(f_x, f_y, np.ascontiguousarray(valid, bool).reshape(-1), out)
    return out.reshape(shape)


@numba.njit(cache=cache.ON_DISK, nogil=True, error_model="numpy")
def _costs(slope, known, lethal, vegetation, graded, threshold, vegetation_cost, out):  # pragma: no cover
    """The cost per cell: -1 unknown, 100 lethal, else the free cost (0, or 1 + floor(98 q) with
    q = clip(slope / threshold, 0, 1) in float32), raised to ``vegetation_cost`` on vegetation."""
    for k in range(slope.shape[0]):
        free = np.int16(layers.COST_FREE)
        if graded:
            q = slope[k] / threshold
            q = min(max(q, np.float32(0.0)), np.float32(1.0)) if not np.isnan(q) else q
            g = np.float32(1.0) + np.floor(np.float32(layers.COST_GRADED_MAX - 1) * q)
            free = np.int16(layers.COST_FREE) if np.isnan(g) else np.int16(g)
        if vegetation[k] and vegetation_cost > free:
            free = vegetation_cost
        value = np.int16(layers.COST_LETHAL) if lethal[k] else free
        out[k] = np.int8(value) if known[k] else np.int8(layers.UNKNOWN_COST)


def cost_layer(slope_rad: np.ndarray, known: np.ndarray, lethal: np.ndarray, params: LethalParams,
               vegetation: np.ndarray | None = None) -> np.ndarray:
    """:func:`slopemap.core.lethal.cost_layer`, compiled: same arguments, same result to the bit."""
    shape = np.shape(known)
    flat = [np.ascontiguousarray(a, bool).reshape(-1) for a in (known, lethal)]
    veg = (np.zeros(flat[0].shape, bool) if vegetation is None or params.vegetation_cost <= 0
           else np.ascontiguousarray(vegetation, bool).reshape(-1))
    slope = np.ascontiguousarray(slope_rad, np.float32).reshape(-1)
    out = np.empty(flat[0].shape, np.int8)
    # the threshold in float32, as numpy divides a float32 array by a Python float
    threshold = np.float32(math.radians(params.lethal_slope_deg))
    _costs(slope, flat[0], flat[1], veg, params.graded_cost, threshold, np.int16(max(params.vegetation_cost, 0)), out)
    return out.reshape(shape)


@numba.njit(cache=cache.ON_DISK, nogil=True, error_model="numpy")
def _heading_cells(known, lethal, slope, steep_rad, all_bits, blocked, steep, candidate):  # pragma: no cover
    """Per cell: the start of the bitmask (unknown, all bits when lethal, else none), steep, and
    steep, known and not lethal."""
    for k in range(known.shape[0]):
        kn, le = known[k], lethal[k]
        s = slope[k] > steep_rad
        blocked[k] = np.uint16(layers.UNKNOWN_U16) if not kn else (all_bits if le else np.uint16(0))
        steep[k] = s
        candidate[k] = s & kn & (not le)


def heading_cells(known: np.ndarray, lethal_mask: np.ndarray, slope_rad: np.ndarray, steep_rad: float,
                  heading_bins: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`slopemap.core.traverse.heading_cells`, compiled: same arguments, same result to the bit."""
    shape = np.shape(known)
    kn, le = (np.ascontiguousarray(a, bool).reshape(-1) for a in (known, lethal_mask))
    blocked = np.empty(kn.shape, np.uint16)
    steep, candidate = np.empty(kn.shape, bool), np.empty(kn.shape, bool)
    _heading_cells(kn, le, np.ascontiguousarray(slope_rad, np.float32).reshape(-1), np.float32(steep_rad),
                   np.uint16((1 << heading_bins) - 1), blocked, steep, candidate)
    return blocked.reshape(shape), steep.reshape(shape), candidate.reshape(shape)


def warm_up() -> None:
    """Compile (or load from the on-disk cache) before the first real cloud needs it."""
    h = np.zeros((3, 3), np.float32)
    ok = np.ones((3, 3), bool)
    gradient_norm(h, h, ok)
    spike_candidates(h, ok, 0.5)
    heading_cells(ok, ok, h, 0.2, 16)
    for graded in (False, True):
        cost_layer(h, ok, ok, LethalParams(graded_cost=graded), ok)
        cost_layer(h, ok, ok, LethalParams(graded_cost=graded))
