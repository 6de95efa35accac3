"""The overhang test's polar grid (:func:`slopemap.segment.overhang.passed_under`) as compiled
loops over the returns and the grid (numba), the same labels as its numpy path.

The numpy path takes the horizontal ranges, keeps the usable returns, scatters each one's
elevation with ``np.minimum.at``, takes the suffix minimum row by row and compares each return
with the bin beyond its own, a temporary the size of the cloud at each step. Here the loops keep
``np.minimum``'s choice to the bit (of two equal values, the second; a NaN wins) and compute in
float32 as numpy does; the range is libm's ``hypotf``, as numpy's. The azimuths stay numpy's
``arctan2`` (whose vector code differs from libm's in the last bit), so the bins are the same
(``tests/unit/test_segment_equivalence.py``). The loops need no ground labels and hold no GIL:
they may run while the segmentation that makes the labels runs.
"""

from __future__ import annotations

import numba
import numpy as np

from slopemap.compiled import cache


@numba.njit(cache=cache.ON_DISK, nogil=True, error_model="numpy")
def passed_under_all(xyz, angle, min_range, max_range, per_m, margin, bins, azimuths, half_turn, per_rad,
                     under):  # pragma: no cover - compiled
    """``under`` (bool ``(N,)``): whether each usable return of ``xyz`` (float32 ``(N, 3)``;
    horizontal range ``r`` from ``min_range`` to below ``max_range``, finite z) has, beyond its
    range bin (``int(r * per_m)``) at its azimuth bin (``int((angle + half_turn) * per_rad)``,
    at most ``azimuths - 1``; ``angle`` float32 ``(N,)``, numpy's ``arctan2(y, x)``), a lowest
    elevation (``z / r``, float32) below ``(z - margin) / r``; False for the others."""
    n = xyz.shape[0]
    lowest = np.full(bins * azimuths, np.inf, np.float32)
    cell = np.full(n, -1, np.int64)
    r_of = np.empty(n, np.float32)
    k_max = 0
    for j in range(n):
        x, y, z = xyz[j, 0], xyz[j, 1], xyz[j, 2]
        r = np.hypot(x, y)
        r_of[j] = r
        if not (r >= min_range and r < max_range and np.isfinite(z)):
            continue
        a = min(np.int64((angle[j] + half_turn) * per_rad), azimuths - 1)
        k = np.int64(r * per_m)
        k_max = max(k_max, k)
        c = k * azimuths + a
        cell[j] = c
        e = z / r
        low = lowest[c]
        if not (low < e or np.isnan(low)):  # np.minimum(low, e)
            lowest[c] = e
    for row in range(k_max - 1, -1, -1):
        for col in range(azimuths):
            a, b = lowest[row * azimuths + col], lowest[(row + 1) * azimuths + col]
            if not (a < b or np.isnan(a)):  # np.minimum(a, b)
                lowest[row * azimuths + col] = b
    for j in range(n):
        c = cell[j]
        under[j] = c >= 0 and lowest[c + azimuths] < (xyz[j, 2] - margin) / r_of[j]


def warm_up() -> None:
    """Compile (or load from the on-disk cache) for the layouts a cloud comes in (contiguous or a
    strided view, writable or read-only) before the first raw cloud needs them."""
    base = np.array([[1.0, 0.0, 0.0, 0.0], [2.0, 0.0, 1.0, 0.0]], np.float32)
    for xyz in (base[:, :3], np.ascontiguousarray(base[:, :3])):
        for writable in (True, False):
            view = xyz.view()
            view.setflags(write=writable)
            for min_range in (np.float32(0.5), np.float64(0.5)):
                passed_under_all(view, np.zeros(2, np.float32), min_range, np.float32(120.0), np.float32(2.0),
                                 np.float32(0.5), 8, 4, np.float32(np.pi), np.float32(0.6), np.zeros(2, np.bool_))
