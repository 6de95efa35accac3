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
(:mod:`slopemap.compiled.rays`) and do not need the candidates, so :class:`PassedUnder` can run
them while the segmentation that makes the candidates runs. No sort.
"""

from __future__ import annotations

import concurrent.futures
import threading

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
    rays_in = _Rays(xyz, min_range_m)
    if not candidates[rays_in.idx].any():
        return np.zeros(len(xyz), bool)
    return PassedUnder(rays_in, margin_m).of(candidates)


class _Rays:
    """A cloud's usable returns on the polar grid, numpy's azimuths and ranges (their bits decide
    the bins).

    Attributes:
        n: the cloud's points. idx: int64 ``(M,)``, the usable returns' rows (finite, from
            ``min_range_m`` to ``MAX_RANGE_M`` horizontally). r, z: float32 ``(M,)``, m, their
            horizontal range and height. azimuth: int64 ``(M,)``, their azimuth bins.
    """

    def __init__(self, xyz: np.ndarray, min_range_m: float) -> None:
        x, y, z = (np.asarray(xyz[:, k], np.float32) for k in range(3))
        r = np.hypot(x, y)
        with np.errstate(invalid="ignore"):
            usable = (r >= min_range_m) & (r < MAX_RANGE_M) & np.isfinite(z)
        self.n = len(xyz)
        self.idx = idx = np.flatnonzero(usable)
        self.r, self.z = r[idx], z[idx]
        a = ((np.arctan2(y[idx], x[idx]) + np.float32(np.pi)) * np.float32(AZIMUTH_BINS / (2 * np.pi))).astype(np.int64)
        np.minimum(a, AZIMUTH_BINS - 1, out=a)
        self.azimuth = a


class PassedUnder:
    """The overhang test of one cloud, its polar grid built before the candidates are known.

    With an ``executor`` the grid's compiled loops (which let go of the GIL) run on its thread,
    beside whatever the caller runs next (Patchwork++ on the same cloud); :meth:`of` waits for
    them. The labels are :func:`passed_under`'s.

    Args:
        xyz: float ``(N, 3)``, m, as :func:`passed_under` takes it (or the returns of one, ``_Rays``).
        margin_m, min_range_m: as :func:`passed_under`'s.
        executor: where the loops run (None: here, now).
    """

    def __init__(self, xyz: np.ndarray | _Rays, margin_m: float, min_range_m: float = 0.5, *,
                 executor: concurrent.futures.Executor | None = None) -> None:
        self._rays = rays_in = xyz if isinstance(xyz, _Rays) else _Rays(xyz, min_range_m)
        self._under = np.empty(len(rays_in.idx), bool)
        # Per range-major bin (azimuth within range), the lowest elevation of its returns; its suffix
        # minimum along the range gives the lowest elevation of every return at least that far, and a
        # point reads the range bin after its own (the last holds no point: MAX_RANGE_M is left out).
        # Compiled: a scatter-minimum, a suffix minimum and a comparison, no temporaries.
        # numba loads with the first raw cloud, not with the configuration that names this package.
        from slopemap.compiled import rays

        bins = int(np.ceil(MAX_RANGE_M / RANGE_BIN_M)) + 1
        args = (rays_in.r, rays_in.z, rays_in.azimuth, np.float32(1.0 / RANGE_BIN_M), np.float32(margin_m), bins,
                AZIMUTH_BINS, self._under)
        self._done: concurrent.futures.Future | None = None
        if executor is None:
            rays.passed_under_bins(*args)
            return
        started = threading.Event()

        def run() -> None:
            started.set()
            rays.passed_under_bins(*args)

        self._done = executor.submit(run)
        # The loops must hold the thread before the caller goes on: a binding that keeps the GIL
        # while it runs would otherwise keep them from starting until it returns.
        started.wait()

    def of(self, candidates: np.ndarray) -> np.ndarray:
        """bool ``(N,)``: which of ``candidates`` (bool ``(N,)``) a farther return's ray passed under."""
        if self._done is not None:
            self._done.result()
        idx = self._rays.idx
        out = np.zeros(self._rays.n, bool)
        hit = idx[self._under]
        out[hit] = candidates[hit]
        return out
