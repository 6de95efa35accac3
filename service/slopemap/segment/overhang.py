"""Overhangs: points a ray passed under cannot be ground.

A LiDAR ray that returned from farther out went through the air below every point it passed
under; ground has solid earth below it, so a point some ray passed under by more than a margin
stands on nothing: the underside of a crown, a branch or a bridge that a plane fit took for the
lowest plane of its patch. On a hill the ray to the far side passes over the crest, never under
it, so the test holds on any terrain.

On a polar grid of azimuth and range bins, each bin holds the lowest elevation (``z / r``) of its
returns; a suffix minimum along the range gives, for every bin, the lowest elevation of all
returns farther out, and a point ``(r, z)`` is passed under when that is below ``(z - margin) /
r``. The azimuths and ranges are numpy's; the bins' loops are compiled
(:mod:`slopemap.compiled.rays`). No sort.
"""

from __future__ import annotations

import numpy as np

#: Azimuth bins per revolution: at 20 m a bin is 0.12 m wide, about a ray's footprint.
AZIMUTH_BINS = 1024
#: Range bins, m: rays are compared with the points of nearer bins only.
RANGE_BIN_M = 0.5
#: Farther returns than this are left out, m.
MAX_RANGE_M = 120.0


def passed_under(xyz: np.ndarray, candidates: np.ndarray, margin_m: float, min_range_m: float = 0.5) -> np.ndarray:
    """Which ``candidates`` some farther return's ray passed under by more than ``margin_m``.

    Args:
        xyz: float ``(N, 3)``, m, the sensor at the origin, z up (levelled); non-finite rows are
            neither candidates nor rays.
        candidates: bool ``(N,)``, the points to test (the segmentation's ground).
        margin_m: how far below a point a ray must pass, m.
        min_range_m: points nearer than this horizontally are left alone, m.

    Returns:
        bool ``(N,)``: the candidates with free space below them.
    """
    x, y, z = (np.asarray(xyz[:, k], np.float32) for k in range(3))
    r = np.hypot(x, y)
    with np.errstate(invalid="ignore"):
        usable = (r >= min_range_m) & (r < MAX_RANGE_M) & np.isfinite(z)
    out = np.zeros(len(xyz), bool)
    idx = np.flatnonzero(usable)
    if not candidates[idx].any():
        return out
    ri, zi = r[idx], z[idx]
    a = ((np.arctan2(y[idx], x[idx]) + np.float32(np.pi)) * np.float32(AZIMUTH_BINS / (2 * np.pi))).astype(np.int64)
    np.minimum(a, AZIMUTH_BINS - 1, out=a)
    bins = int(np.ceil(MAX_RANGE_M / RANGE_BIN_M)) + 1
    # Per range-major bin (azimuth within range), the lowest elevation of its returns; its suffix
    # minimum along the range gives the lowest elevation of every return at least that far, and a
    # point reads the range bin after its own (the last holds no point: MAX_RANGE_M is left out).
    # Compiled: a scatter-minimum, a suffix minimum and a comparison, no temporaries.
    # numba loads with the first raw cloud, not with the configuration that names this package.
    from slopemap.compiled import rays

    under = np.empty(len(idx), bool)
    rays.passed_under_bins(ri, zi, a, np.float32(1.0 / RANGE_BIN_M), np.float32(margin_m), bins, AZIMUTH_BINS, under)
    hit = idx[under]
    out[hit] = candidates[hit]
    return out
