"""Heights above the ground (:func:`slopemap.segment.height.height_above_ground`) with the passes
over the points compiled (numba), the same bits as its numpy path.

The numpy path gathers the ground points, bins them with ``np.bincount`` and gathers the other
finite points to read their cells, each step a temporary the size of the cloud. Here three loops
over the points do it in place: the ground's bounding box, the per-cell count and float64 sum of
its heights (in point order, as ``bincount`` adds), and each other point's height over its cell,
in the points' own precision where numpy computes in it (the division by the cell side) and in
float64 where numpy promotes (the sums, the difference with the grid). The mean and the fill of
the small grid are one more loop, over its cells, summing in OpenCV's order
(``tests/unit/test_segment_equivalence.py``).
"""

from __future__ import annotations

import numba
import numpy as np

from slopemap.compiled import cache


@numba.njit(cache=cache.ON_DISK, nogil=True, error_model="numpy")
def ground_bounds(xyz, ground, cell):  # pragma: no cover - compiled
    """``(n, ix_min, ix_max, iy_min, iy_max)``: how many ``ground`` rows of ``xyz`` there are and
    the range of their cells' columns and rows (``floor(x / cell)``, ``cell`` of the points' dtype)."""
    n = 0
    ix_min = iy_min = np.int64(0)
    ix_max = iy_max = np.int64(0)
    for k in range(xyz.shape[0]):
        if not ground[k]:
            continue
        ix = np.int64(np.floor(xyz[k, 0] / cell))
        iy = np.int64(np.floor(xyz[k, 1] / cell))
        if n == 0:
            ix_min = ix_max = ix
            iy_min = iy_max = iy
        else:
            ix_min, ix_max = min(ix_min, ix), max(ix_max, ix)
            iy_min, iy_max = min(iy_min, iy), max(iy_max, iy)
        n += 1
    return n, ix_min, ix_max, iy_min, iy_max


@numba.njit(cache=cache.ON_DISK, nogil=True, error_model="numpy")
def ground_sums(xyz, ground, cell, ix0, iy0, cols, count, total):  # pragma: no cover - compiled
    """Adds each ground point to its cell's ``count`` (int64) and float64 ``total`` of heights, in
    point order."""
    for k in range(xyz.shape[0]):
        if ground[k]:
            key = (np.int64(np.floor(xyz[k, 1] / cell)) - iy0) * cols + (np.int64(np.floor(xyz[k, 0] / cell)) - ix0)
            count[key] += 1
            total[key] += np.float64(xyz[k, 2])


@numba.njit(cache=cache.ON_DISK, nogil=True, error_model="numpy")
def _neighbour_mean(before, r, c):  # pragma: no cover - compiled
    """The mean of the known 8-neighbours of cell ``(r, c)`` of ``before``, NaN without one: the
    sums in cv2.filter2D's order (the neighbours row by row, from +0.0; an empty neighbour's 0
    changes no sum)."""
    rows, cols = before.shape
    known = 0.0
    total_m = 0.0
    for rr in range(max(r - 1, 0), min(r + 2, rows)):
        for cc in range(max(c - 1, 0), min(c + 2, cols)):
            v = before[rr, cc]
            # Selects, not branches (a grid's holes are unpredictable); the centre is empty,
            # never counted, and adding +0.0 to a sum that started at +0.0 keeps its bits.
            empty = np.isnan(v)
            total_m += 0.0 if empty else v
            known += 0.0 if empty else 1.0
    return total_m / known if known > 0.5 else np.nan


@numba.njit(cache=cache.ON_DISK, nogil=True, error_model="numpy")
def filled_means(count, total, passes, height):  # pragma: no cover - compiled
    """``height`` (float64 ``(rows, cols)``): each cell's mean ``total / count`` (flat, row-major),
    NaN without ground; then ``passes`` times, each empty cell with known 8-neighbours takes
    their mean, each pass reading the one before's: the bits of
    :func:`slopemap.segment.height.fill_from_neighbours`. Only the empty cells next to a cell
    known or filled the pass before are visited: no other can fill."""
    rows, cols = height.shape
    n = rows * cols
    for r in range(rows):
        for c in range(cols):
            k = count[r * cols + c]
            height[r, c] = total[r * cols + c] / np.float64(k) if k > 0 else np.nan
    if passes <= 0:
        return
    before = height.copy()
    # The cells to visit in this pass, and the pass each cell was last listed for (no duplicates).
    visit = np.empty(n, np.int64)
    listed = np.full(n, -1, np.int64)
    m = 0
    for r in range(rows):
        for c in range(cols):
            if np.isnan(height[r, c]):
                continue
            for rr in range(max(r - 1, 0), min(r + 2, rows)):
                for cc in range(max(c - 1, 0), min(c + 2, cols)):
                    cell = rr * cols + cc
                    if np.isnan(height[rr, cc]) and listed[cell] != 0:
                        listed[cell] = 0
                        visit[m] = cell
                        m += 1
    filled = np.empty(n, np.int64)
    for p in range(passes):
        f = 0
        for j in range(m):
            cell = visit[j]
            r, c = cell // cols, cell % cols
            value = _neighbour_mean(before, r, c)
            if not np.isnan(value):
                height[r, c] = value
                filled[f] = cell
                f += 1
        if f == 0:
            return
        m = 0
        for j in range(f):
            cell = filled[j]
            r, c = cell // cols, cell % cols
            before[r, c] = height[r, c]
        for j in range(f):
            cell = filled[j]
            r, c = cell // cols, cell % cols
            for rr in range(max(r - 1, 0), min(r + 2, rows)):
                for cc in range(max(c - 1, 0), min(c + 2, cols)):
                    nb = rr * cols + cc
                    if np.isnan(before[rr, cc]) and listed[nb] != p + 1:
                        listed[nb] = p + 1
                        visit[m] = nb
                        m += 1


@numba.njit(cache=cache.ON_DISK, nogil=True, error_model="numpy")
def heights_over(xyz, ground, cell, ix0, iy0, height, out):  # pragma: no cover - compiled
    """``out`` (float32, NaN on entry): 0 on ground points, z less the float64 ``height`` (rows,
    cols) of its cell on the other finite points on the grid."""
    rows, cols = height.shape
    for k in range(xyz.shape[0]):
        if ground[k]:
            out[k] = 0.0
            continue
        x, y, z = xyz[k, 0], xyz[k, 1], xyz[k, 2]
        if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(z)):
            continue
        c = np.int64(np.floor(x / cell)) - ix0
        r = np.int64(np.floor(y / cell)) - iy0
        if c >= 0 and c < cols and r >= 0 and r < rows:
            out[k] = np.float32(np.float64(z) - height[r, c])


def warm_up() -> None:
    """Compile (or load from the on-disk cache) for float32 and float64 clouds, writable and
    read-only (numba compiles each apart), before the first raw cloud needs them."""
    for dtype in (np.float32, np.float64):
        for writable in (True, False):
            xyz = np.array([[0.5, 0.5, 0.0], [3.0, 0.5, 1.0], [0.5, 9.0, 1.0]], dtype)
            xyz.setflags(write=writable)
            ground = np.array([True, False, False])
            cell = dtype(1.0)
            ground_bounds(xyz, ground, cell)
            count, total = np.zeros(1, np.int64), np.zeros(1, np.float64)
            ground_sums(xyz, ground, cell, 0, 0, 1, count, total)
            heights_over(xyz, ground, cell, 0, 0, np.zeros((1, 1)), np.full(3, np.nan, np.float32))
    filled_means(np.array([1, 0]), np.array([0.5, 0.0]), 1, np.empty((1, 2)))
