"""Binning as one compiled loop over the points (numba), bit for bit the numpy path's
(:func:`slopemap.core.stages.bin_points`).

The numpy path runs ``np.bincount`` calls (count, height, its square, roughness) over index arrays
it builds first; this loop computes each point's cell and adds it in, in point order and in
float64 as ``bincount`` does, so the sums, and the float32 means and spreads taken from them, are
the same. The sums of a cell sit side by side (one cache line per point on a map larger than the
caches), and one pass over the cells makes every output.
"""

from __future__ import annotations

import dataclasses

import numba
import numpy as np

from slopemap.compiled import cache, split
from slopemap.core.stages import Binned


#: Columns of the per-cell accumulator: count, then the float64 sums of z, z squared and roughness.
_COUNT, _Z, _Z2, _R = 0, 1, 2, 3


@numba.njit(cache=cache.ON_DISK, nogil=True, error_model="numpy")
def _accumulate(xyz, rough, has_rough, scale, origin_ix, origin_iy, rows, cols, acc):  # pragma: no cover - compiled
    """Per-point cell, count and float64 sums (of z, z squared and roughness) into ``acc`` (one row
    of ``(count, z, z^2[, r])`` per cell: a point touches one cache line, not four arrays' lines);
    returns ``(kept, nonfinite)``. The count is a float64, exact far beyond any cloud's size."""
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
            acc[cell, _COUNT] += 1.0
            acc[cell, _Z] += z
            z64 = np.float64(z)
            acc[cell, _Z2] += z64 * z64
            if has_rough:
                acc[cell, _R] += r
            kept += 1
        elif not (finite_values and np.isfinite(x) and np.isfinite(y)):
            nonfinite += 1
    return kept, nonfinite


@numba.njit(cache=cache.ON_DISK, nogil=True, error_model="numpy")
def _finish(acc, has_rough, min_points, count, valid, height, rough, spread):  # pragma: no cover - compiled
    """Every per-cell output of the sums (of the cells of one part: each argument its slice) in one
    pass: the count, the valid mask, the float32 means and the spread
    (:func:`slopemap.core.stages.spread_of`'s float64 operations in its order).

    The numpy path's NaNs to the bit: an empty cell's mean and spread are its 0 / 0 (computed, not
    a constant, which would carry another NaN's sign), and with ``min_points`` above 1 a cell
    with too few points takes the NaN that path assigns."""
    for cell in range(acc.shape[0]):
        n = acc[cell, _COUNT]
        count[cell] = np.int64(n)
        valid[cell] = n >= min_points
        mean = acc[cell, _Z] / n
        if n == 0.0 and min_points <= 1:  # most cells of a fine map: one division gives their NaNs
            spread[cell] = np.float32(mean)
            height[cell] = np.float32(mean)
            if has_rough:
                rough[cell] = np.float32(acc[cell, _R] / n)
            continue
        var = acc[cell, _Z2] / n - mean * mean
        if var < 0.0:  # np.maximum(var, 0) of a finite var
            var = 0.0
        spread[cell] = np.float32(np.sqrt(var))
        if n >= min_points or min_points <= 1:
            height[cell] = np.float32(mean)
            if has_rough:
                rough[cell] = np.float32(acc[cell, _R] / n)
        else:
            height[cell] = np.float32(np.nan)
            if has_rough:
                rough[cell] = np.float32(np.nan)


@dataclasses.dataclass(frozen=True)
class PointBinning:
    """:func:`bin_points` with its outputs split as ``threads`` says, by range of cells; the same
    bits however split. The sums run whole, on the calling thread: split by range of grid rows
    (each range reading every point and adding its own, the same bits) they were slower on two
    threads than on one (README, "Measured numbers")."""

    threads: split.Threads = split.ONE

    def __call__(self, xyz: np.ndarray, roughness: np.ndarray | None, *, origin_ix: int, origin_iy: int,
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
        acc = np.zeros((cells, 4 if has_rough else 3), np.float64)
        kept, nonfinite = _accumulate(np.ascontiguousarray(xyz), rough, has_rough, scale, ox, oy, rows, cols, acc)
        channels = np.empty((2 if has_rough else 1, cells), np.float32)
        count = np.empty(cells, np.int64)
        spread = np.empty(cells, np.float32)
        valid = np.empty(cells, bool)
        # each part its slices: a loop over whole arrays compiles to faster code than one between bounds
        self.threads.run(_finish, [(acc[c0:c1], has_rough, min_points, count[c0:c1], valid[c0:c1],
                                    channels[0, c0:c1], channels[-1, c0:c1], spread[c0:c1])
                                   for c0, c1 in self.threads.ranges(cells, cells, 4)])
        channels = channels.reshape(-1, rows, cols)
        n_outside = xyz.shape[0] - kept - nonfinite
        return Binned(channels[0], channels[1] if has_rough else None, valid.reshape(shape), count.reshape(shape),
                      nonfinite, n_outside, channels, spread.reshape(shape))


#: The binning on the calling thread alone.
bin_points = PointBinning()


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
                for binning in (bin_points, PointBinning(split.Threads(2, min_cells=0))):  # whole and split
                    binning(xyz, rough, origin_ix=0, origin_iy=0, shape=(2, 2), resolution_m=1.0)
