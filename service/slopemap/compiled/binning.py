"""Binning as one compiled loop over the points (numba), bit for bit the numpy path's
(:func:`slopemap.core.stages.bin_points`).

The numpy path runs three ``np.bincount`` calls (count, height, roughness) over index arrays it
builds first; this loop computes each point's cell and adds it in, in point order and in float64
as ``bincount`` does, so the sums, and the float32 means taken from them, are the same.
"""

from __future__ import annotations

import numba
import numpy as np

from slopemap.compiled import cache
from slopemap.core import stages
from slopemap.core.stages import Binned


@numba.njit(cache=cache.ON_DISK, nogil=True, error_model="numpy")
def _accumulate(xyz, rough, has_rough, scale, origin_ix, origin_iy, rows, cols, count, z_sum,
                z2_sum, r_sum):  # pragma: no cover - compiled
    """Per-point cell, count and float64 sums (of z, z squared and roughness); returns ``(kept, nonfinite)``."""
    kept = 0
    nonfinite = 0
    for k in range(xyz.shape[0]):
        x, y, z = xyz[k, 0], xyz[k, 1], xyz[k, 2]
        fx = x * scale - origin_ix
        fy = y * scale - origin_iy
        r = rough[k] if has_rough else z
        finite_values = np.isfinite(z) and np.isfinite(r)
        if fx >= 0 and fx < cols and fy >= 0 and fy < rows and finite_values:
            cell = int(fy) * cols + int(fx)
            count[cell] += 1
            z_sum[cell] += z
            z64 = np.float64(z)
            z2_sum[cell] += z64 * z64
            if has_rough:
                r_sum[cell] += r
            kept += 1
        elif not (finite_values and np.isfinite(x) and np.isfinite(y)):
            nonfinite += 1
    return kept, nonfinite


@numba.njit(cache=cache.ON_DISK, nogil=True, error_model="numpy")
def _means(count, sums, out, min_points):  # pragma: no cover - compiled
    for cell in range(count.shape[0]):
        n = count[cell]
        # The numpy path's NaNs to the bit: with min_points 1 an empty cell's 0 / 0, else the NaN
        # it assigns to every cell with too few points.
        if n >= min_points or min_points <= 1:
            out[cell] = np.float32(sums[cell] / n)
        else:
            out[cell] = np.float32(np.nan)


def bin_points(xyz: np.ndarray, roughness: np.ndarray | None, *, origin_ix: int, origin_iy: int,
               shape: tuple[int, int], resolution_m: float, min_points: int = 1) -> Binned:
    """:func:`slopemap.core.stages.bin_points`, compiled: same arguments, same result to the bit."""
    xyz = np.asarray(xyz)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise ValueError(f"xyz must be shaped (N, 3), got {xyz.shape}")
    if roughness is not None and np.shape(roughness) != (xyz.shape[0],):
        raise ValueError(f"roughness must be shaped ({xyz.shape[0]},), got {np.shape(roughness)}")
    if xyz.dtype not in (np.float32, np.float64):
        xyz = xyz.astype(np.float64)
    rows, cols = shape
    cells = rows * cols
    dtype = xyz.dtype.type
    # The numpy path's arithmetic in the points' own precision: x * (1 / r), minus the origin.
    scale, ox, oy = dtype(1.0 / resolution_m), dtype(origin_ix), dtype(origin_iy)
    has_rough = roughness is not None
    # contiguous, as the points are: a strided field of a cloud's record would be compiled for apart
    rough = np.ascontiguousarray(roughness, dtype) if has_rough else np.empty(0, dtype)
    count = np.zeros(cells, np.int64)
    z_sum = np.zeros(cells, np.float64)
    z2_sum = np.zeros(cells, np.float64)
    r_sum = np.zeros(cells if has_rough else 0, np.float64)
    kept, nonfinite = _accumulate(np.ascontiguousarray(xyz), rough, has_rough, scale, ox, oy, rows, cols,
                                  count, z_sum, z2_sum, r_sum)
    channels = np.empty((2 if has_rough else 1, cells), np.float32)
    _means(count, z_sum, channels[0], min_points)
    if has_rough:
        _means(count, r_sum, channels[1], min_points)
    channels = channels.reshape(-1, rows, cols)
    valid = (count >= min_points).reshape(shape)
    n_outside = xyz.shape[0] - kept - nonfinite
    return Binned(channels[0], channels[1] if has_rough else None, valid, count.reshape(shape), nonfinite,
                  n_outside, channels, stages.spread_of(count, z_sum, z2_sum).reshape(shape))


def warm_up() -> None:
    """Compile (or load from the on-disk cache) for float32 and float64 clouds, with and without
    roughness, writable (a transformed cloud) and read-only (a map-frame cloud read in place from
    its message: numba compiles each apart), before the first real cloud needs it."""
    for dtype in (np.float32, np.float64):
        for xyz_writable in (True, False):
            xyz = np.array([[0.5, 0.5, 1.0], [9.0, 9.0, 1.0]], dtype)
            xyz.setflags(write=xyz_writable)
            for rough_writable in (None, True, False):
                rough = None if rough_writable is None else np.zeros(2, dtype)
                if rough is not None:
                    rough.setflags(write=rough_writable)
                bin_points(xyz, rough, origin_ix=0, origin_iy=0, shape=(2, 2), resolution_m=1.0)
