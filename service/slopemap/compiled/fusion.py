"""The fusion step as one compiled loop over the cells (numba), bit for bit the numpy and OpenCV
path's (:func:`slopemap.core.fusion.update_vector` and ``update_scalar``).

The reference makes a dozen full-grid passes (gain, variance, two lerps, the masked selections),
each rounding to float32 as it goes; this loop does the same float32 operations in the same order
per cell, in one pass.
"""

from __future__ import annotations

import dataclasses

import numba
import numpy as np

from slopemap.compiled import cache, split
from slopemap.core.params import FusionParams

# The nopython kernels of this package (here, in binning.py and fill.py) take every array and scalar
# as its own parameter, flat: numba compiles plain arrays and numbers, not dataclasses or tuples of
# arrays, so their long parameter lists stay (tests/unit/test_signatures.py allows them by name).
# The Python functions that call them take the core's grouped arguments.


@numba.njit(cache=cache.ON_DISK, nogil=True, error_model="numpy", inline="always")
def _variance_step(k, variance, known, v_new, observed, floor, out_var, out_known):  # pragma: no cover
    """Cell ``k``'s variance and known flag after the step, and what its value does: ``(0, _)``
    keep (not observed), ``(1, _)`` take the measurement (a first observation), ``(2, gain)`` the
    Kalman step, k = v / (v + v_new), v' = k v_new (floored at ``floor``)."""
    obs, kn = observed[k], known[k]
    out_known[k] = kn or obs
    if not obs:
        out_var[k] = variance[k]
        return 0, np.float32(0.0)
    if kn:
        var = variance[k]
        gain = var / (var + v_new[k])
        new_var = gain * v_new[k]
        case = 2
    else:
        gain = np.float32(0.0)
        new_var = v_new[k]
        case = 1
    if floor > 0 and new_var < floor:
        new_var = floor
    out_var[k] = new_var
    return case, gain


@numba.njit(cache=cache.ON_DISK, nogil=True, error_model="numpy", inline="always")
def _blend(case, gain, value, measured):  # pragma: no cover - compiled
    """The value after :func:`_variance_step`'s case: x, m, or x + k (m - x) in the reference's order."""
    if case == 2:
        return (measured - value) * gain + value
    return measured if case == 1 else value


@numba.njit(cache=cache.ON_DISK, nogil=True, error_model="numpy")
def _update(vx, vy, variance, known, mx, my, v_new, observed, floor, out_x, out_y, out_var,
            out_known):  # pragma: no cover - compiled
    for k in range(vx.shape[0]):
        case, gain = _variance_step(k, variance, known, v_new, observed, floor, out_var, out_known)
        out_x[k] = _blend(case, gain, vx[k], mx[k])
        out_y[k] = _blend(case, gain, vy[k], my[k])


@numba.njit(cache=cache.ON_DISK, nogil=True, error_model="numpy")
def _update1(v, variance, known, m, v_new, observed, floor, out_v, out_var, out_known):  # pragma: no cover
    for k in range(v.shape[0]):
        case, gain = _variance_step(k, variance, known, v_new, observed, floor, out_var, out_known)
        out_v[k] = _blend(case, gain, v[k], m[k])


@numba.njit(cache=cache.ON_DISK, nogil=True, error_model="numpy")
def _update_with_parts(vx, vy, variance, known, mx, my, v_new, observed, floor, out_x, out_y, out_var, out_known,
                       root, px, py, dir_var):  # pragma: no cover - compiled
    """:func:`_update`, then :func:`_gradient_parts` of each cell's result while it is in hand."""
    for k in range(vx.shape[0]):
        case, gain = _variance_step(k, variance, known, v_new, observed, floor, out_var, out_known)
        x = _blend(case, gain, vx[k], mx[k])
        y = _blend(case, gain, vy[k], my[k])
        out_x[k] = x
        out_y[k] = y
        n2 = x * x + y * y
        root[k] = np.sqrt(n2)
        px[k] = np.float32(0.0) if np.isnan(x) else x
        py[k] = np.float32(0.0) if np.isnan(y) else y
        dir_var[k] = out_var[k] / n2


def _flat(values: tuple, masks: tuple) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """The grids as the kernels take them, flat and C-contiguous: ``values`` in float32 and
    ``masks`` as bool (views where they are so already)."""
    return ([np.ascontiguousarray(a, np.float32).reshape(-1) for a in values],
            [np.ascontiguousarray(a, bool).reshape(-1) for a in masks])


@dataclasses.dataclass(frozen=True)
class FusionSteps:
    """The fusion steps with their loops split as ``threads`` says, by range of cells: every cell's
    step reads and writes only that cell, so the bits are the same however split."""

    threads: split.Threads = split.ONE

    def _run(self, kernel, args: tuple) -> None:
        """``kernel`` over ranges of cells: each part gets the slices of the flat arrays (a loop over
        a whole array compiles to faster code than one between bounds), the scalars as they are."""
        cells = args[0].shape[0]
        # small parts: a thread that starts late takes fewer
        self.threads.run(kernel, [tuple(x[a:b] if isinstance(x, np.ndarray) else x for x in args)
                                  for a, b in self.threads.ranges(cells, cells, 4)])

    def update_scalar(self, value: np.ndarray, variance: np.ndarray, known: np.ndarray, measured: np.ndarray,
                      v_new: np.ndarray, observed: np.ndarray, params: FusionParams):
        """:func:`slopemap.core.fusion.update_scalar`, compiled: same arguments, same result to the bit."""
        shape = np.shape(value)
        (f_v, f_var, f_m, f_vn), (kn, obs) = _flat((value, variance, measured, v_new), (known, observed))
        out_v, out_var = np.empty(kn.shape, np.float32), np.empty(kn.shape, np.float32)
        out_known = np.empty(kn.shape, bool)
        floor = np.float32(params.variance_floor)
        self._run(_update1, (f_v, f_var, kn, f_m, f_vn, obs, floor, out_v, out_var, out_known))
        return out_v.reshape(shape), out_var.reshape(shape), out_known.reshape(shape)

    def update_vector_and_slope(self, value: tuple[np.ndarray, np.ndarray], variance: np.ndarray, known: np.ndarray,
                                measured: tuple[np.ndarray, np.ndarray], v_new: np.ndarray, observed: np.ndarray,
                                params: FusionParams):
        """:func:`slopemap.core.fusion.update_vector_and_slope`, compiled: same arguments, same result to
        the bit. One pass updates the gradient and takes the elementwise steps of its slope, so the
        fused arrays are not read back from memory."""
        (vx, vy), (mx, my) = value, measured
        shape = np.shape(vx)
        (f_vx, f_vy, f_var, f_mx, f_my, f_vn), (kn, obs) = _flat((vx, vy, variance, mx, my, v_new), (known, observed))
        out_x, out_y, out_var, root, px, py, dir_var = (np.empty(kn.shape, np.float32) for _ in range(7))
        out_known = np.empty(kn.shape, bool)
        floor = np.float32(params.variance_floor)
        self._run(_update_with_parts, (f_vx, f_vy, f_var, kn, f_mx, f_my, f_vn, obs, floor, out_x, out_y, out_var,
                                       out_known, root, px, py, dir_var))
        slope = np.arctan(root)
        direction = np.arctan2(py, px)
        _nan_with(direction, slope)
        return tuple(a.reshape(shape) for a in (out_x, out_y, out_var, out_known, slope, direction, dir_var))

    def update_vector(self, value: tuple[np.ndarray, np.ndarray], variance: np.ndarray, known: np.ndarray,
                      measured: tuple[np.ndarray, np.ndarray], v_new: np.ndarray, observed: np.ndarray,
                      params: FusionParams):
        """:func:`slopemap.core.fusion.update_vector`, compiled: same arguments, same result to the bit."""
        (vx, vy), (mx, my) = value, measured
        shape = np.shape(vx)
        (f_vx, f_vy, f_var, f_mx, f_my, f_vn), (kn, obs) = _flat((vx, vy, variance, mx, my, v_new), (known, observed))
        out_x, out_y, out_var = (np.empty(kn.shape, np.float32) for _ in range(3))
        out_known = np.empty(kn.shape, bool)
        floor = np.float32(params.variance_floor)
        self._run(_update, (f_vx, f_vy, f_var, kn, f_mx, f_my, f_vn, obs, floor, out_x, out_y, out_var, out_known))
        return out_x.reshape(shape), out_y.reshape(shape), out_var.reshape(shape), out_known.reshape(shape)


#: The fusion steps on the calling thread alone.
_ONE = FusionSteps()
update_scalar, update_vector, update_vector_and_slope = _ONE.update_scalar, _ONE.update_vector, \
    _ONE.update_vector_and_slope


@numba.njit(cache=cache.ON_DISK, nogil=True, error_model="numpy")
def _gradient_parts(gx, gy, variance, root, px, py, dir_var):  # pragma: no cover - compiled
    """One pass over the fused gradient for every elementwise step of
    :func:`slopemap.core.stages.slope_of_gradient` but the arctangents: |grad| (a product, a
    product, a sum and a square root, each rounded in float32 as OpenCV rounds it), the components
    with NaN as 0 (``cv2.patchNaNs``) for ``arctan2``, and ``variance / |grad|^2``."""
    for k in range(gx.shape[0]):
        x, y = gx[k], gy[k]
        n2 = x * x + y * y
        root[k] = np.sqrt(n2)
        px[k] = np.float32(0.0) if np.isnan(x) else x
        py[k] = np.float32(0.0) if np.isnan(y) else y
        dir_var[k] = variance[k] / n2


@numba.njit(cache=cache.ON_DISK, nogil=True, error_model="numpy")
def _nan_with(direction, slope):  # pragma: no cover - compiled
    """``direction + (slope - slope)`` in place: + 0, or NaN where the slope is."""
    for k in range(direction.shape[0]):
        direction[k] = direction[k] + (slope[k] - slope[k])


def slope_of_gradient(gx: np.ndarray, gy: np.ndarray, variance: np.ndarray):
    """:func:`slopemap.core.stages.slope_of_gradient`, compiled: same arguments, same result to the bit.

    The arctangents stay numpy's (their last bit is numpy's own); the passes round them, three
    products, sums and copies in the reference, are one loop before them and one after."""
    shape = np.shape(gx)
    f_x, f_y, f_var = (np.ascontiguousarray(a, np.float32).reshape(-1) for a in (gx, gy, variance))
    root, px, py, dir_var = (np.empty(f_x.shape, np.float32) for _ in range(4))
    _gradient_parts(f_x, f_y, f_var, root, px, py, dir_var)
    slope = np.arctan(root)
    direction = np.arctan2(py, px)
    _nan_with(direction, slope)
    return slope.reshape(shape), direction.reshape(shape), dir_var.reshape(shape)


def warm_up() -> None:
    """Compile (or load from the on-disk cache) before the first real cloud needs it."""
    a = np.zeros((2, 2), np.float32)
    m = np.ones((2, 2), bool)
    for steps in (_ONE, FusionSteps(split.Threads(2, min_cells=0))):  # whole and split
        steps.update_vector((a, a), a + 1, m, (a, a), a + 1, m, FusionParams())
        steps.update_scalar(a, a + 1, m, a, a + 1, m, FusionParams())
        steps.update_vector_and_slope((a, a), a + 1, m, (a, a), a + 1, m, FusionParams())
    slope_of_gradient(a, a, a + 1)
