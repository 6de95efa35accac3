"""Overhangs: points a ray passed under cannot be ground.

A LiDAR ray that returned from farther out went through the air below every point it passed
under; ground has solid earth below it, so a point some ray passed under by more than a margin
stands on nothing: the underside of a crown, a branch or a bridge that a plane fit took for the
lowest plane of its patch. On a hill the ray to the far side passes over the crest, never under
it, so the test holds on any terrain.

On a polar grid of azimuth and range bins, each bin holds the lowest elevation (``z / r``) of its
returns; a suffix minimum along the range gives, for every bin, the lowest elevation of all
returns farther out, and a point ``(r, z)`` is passed under when that is below ``(z - margin) /
r``. The azimuths are numpy's; the ranges and the bins' loops are compiled
(:mod:`slopemap.compiled.rays`); neither needs the candidates, so :class:`PassedUnder` can run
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
    return PassedUnder(xyz, margin_m, min_range_m).of(candidates)


class PassedUnder:
    """The overhang test of one cloud, its polar grid built before the candidates are known.

    With an ``executor`` the azimuths (numpy's, which lets go of the GIL in its loop) and the
    grid's compiled loops (which let go of it) run on its thread, beside whatever the caller runs
    next; :meth:`hold` waits until the loops hold the thread, which a call that keeps the GIL
    (Patchwork++'s binding) must wait for, and :meth:`of` for the result. The labels are
    :func:`passed_under`'s.

    Args:
        xyz: float ``(N, 3)``, m, as :func:`passed_under` takes it.
        margin_m, min_range_m: as :func:`passed_under`'s.
        executor: where the azimuths and the loops run (None: here, now).
    """

    def __init__(self, xyz: np.ndarray, margin_m: float, min_range_m: float = 0.5, *,
                 executor: concurrent.futures.Executor | None = None) -> None:
        pts = np.asarray(xyz, np.float32)
        self._under = np.empty(len(pts), bool)
        # Per range-major bin (azimuth within range), the lowest elevation of its returns; its suffix
        # minimum along the range gives the lowest elevation of every return at least that far, and a
        # point reads the range bin after its own (the last holds no point: MAX_RANGE_M is left out).
        # Compiled: the ranges, a scatter-minimum, a suffix minimum and a comparison, no temporaries.
        # numba loads with the first raw cloud, not with the configuration that names this package.
        from slopemap.compiled import rays

        bins = int(np.ceil(MAX_RANGE_M / RANGE_BIN_M)) + 1
        # The range compared as numpy compares a float32 array with the scalar.
        min_range = np.result_type(np.float32, min_range_m).type(min_range_m)
        settings = (min_range, np.float32(MAX_RANGE_M), np.float32(1.0 / RANGE_BIN_M), np.float32(margin_m), bins,
                    AZIMUTH_BINS, np.float32(np.pi), np.float32(AZIMUTH_BINS / (2 * np.pi)), self._under)
        self._done: concurrent.futures.Future | None = None
        self._holding = threading.Event()

        def run() -> None:
            try:
                # numpy's arctan2, over contiguous columns: its vector code is the one that gave the bins.
                angle = np.arctan2(np.ascontiguousarray(pts[:, 1]), np.ascontiguousarray(pts[:, 0]))
            finally:  # an error is the result's: no caller waits for loops that never start
                self._holding.set()
            rays.passed_under_all(pts, angle, *settings)

        if executor is None:
            run()
        else:
            self._done = executor.submit(run)

    def hold(self) -> None:
        """Returns once the grid's loops hold their thread (at once without an executor): a binding
        that keeps the GIL while it runs would otherwise keep them from starting until it returns."""
        self._holding.wait()

    def of(self, candidates: np.ndarray) -> np.ndarray:
        """bool ``(N,)``: which of ``candidates`` (bool ``(N,)``) a farther return's ray passed under."""
        if self._done is not None:
            self._done.result()
        return self._under & candidates
