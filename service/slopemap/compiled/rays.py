"""The overhang test's polar grid (:func:`slopemap.segment.overhang.passed_under`) as one compiled
loop over the returns and one over the grid (numba), the same labels as its numpy path.

The numpy path scatters each return's elevation with ``np.minimum.at``, takes the suffix minimum
row by row and compares each return with the bin beyond its own, a temporary the size of the
cloud at each step. Here the loops keep ``np.minimum``'s choice to the bit (of two equal values,
the second; a NaN wins) and compute in float32 as numpy does. The azimuths and ranges stay
numpy's (its ``arctan2`` and ``hypot``), so the bins are the same (``tests/unit/test_segment_equivalence.py``).
"""

from __future__ import annotations

import numba
import numpy as np

from slopemap.compiled import cache


@numba.njit(cache=cache.ON_DISK, nogil=True, error_model="numpy")
def passed_under_bins(r, z, azimuth, per_m, margin, bins, azimuths, under):  # pragma: no cover - compiled
    """``under`` (bool, per return): whether the lowest elevation (``z / r``, float32) of the bins
    beyond a return's range bin (``int(r * per_m)``) at its ``azimuth`` bin is below
    ``(z - margin) / r``."""
    lowest = np.full(bins * azimuths, np.inf, np.float32)
    cell = np.empty(r.shape[0], np.int64)
    k_max = 0
    for j in range(r.shape[0]):
        k = np.int64(r[j] * per_m)
        k_max = max(k_max, k)
        cell[j] = k * azimuths + azimuth[j]
        e = z[j] / r[j]
        low = lowest[cell[j]]
        if not (low < e or np.isnan(low)):  # np.minimum(low, e)
            lowest[cell[j]] = e
    for row in range(k_max - 1, -1, -1):
        for col in range(azimuths):
            a, b = lowest[row * azimuths + col], lowest[(row + 1) * azimuths + col]
            if not (a < b or np.isnan(a)):  # np.minimum(a, b)
                lowest[row * azimuths + col] = b
    for j in range(r.shape[0]):
        under[j] = lowest[cell[j] + azimuths] < (z[j] - margin) / r[j]


def warm_up() -> None:
    """Compile (or load from the on-disk cache) before the first raw cloud needs it."""
    r = np.array([1.0, 2.0], np.float32)
    passed_under_bins(r, r, np.zeros(2, np.int64), np.float32(2.0), np.float32(0.5), 8, 4, np.zeros(2, np.bool_))
