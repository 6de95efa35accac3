"""The raw-cloud refinement's elevated cells (:func:`slopemap.segment.refine.elevated_cells`) as
compiled loops over its grid (numba), the same masks as a graph's connected components give.

A numpy path lists every (cell, neighbour) pair of the grid in arrays twelve times the cells, builds
a sparse graph of the linked ones and labels its connected components with scipy. Here one sweep
links the pairs in a union-find forest and keeps the steps, and a pass over the steps marks the
components that rise to or drop to another. The masks depend only on the partition into
components, their sizes and the steps between them, never on how the components are numbered, so
they are the same bits (``tests/unit/test_segment_equivalence.py``). The grid itself, each ground
point's cell and each cell's lowest height, is one loop over the ground points too, and so are
the labels taken off from the masks and the heights (tops, fragments, bases): boolean tests of the
same values, in place of numpy's gathers and scatters.
"""

from __future__ import annotations

import numba
import numpy as np

from slopemap.compiled import cache

#: Neighbour offsets ``(rows, cols)`` within two cells, one of each +/- pair: a gap of one cell
#: (an object's side, whose points are not ground) still links, or steps between, its two sides.
_OFFSETS = np.array([(0, 1), (1, -1), (1, 0), (1, 1),
                     (0, 2), (1, -2), (1, 2), (2, -2), (2, -1), (2, 0), (2, 1), (2, 2)], np.int64)


@numba.njit(cache=cache.ON_DISK, nogil=True, error_model="numpy")
def _root(parent, i):  # pragma: no cover - compiled
    """The root of ``i``'s tree, halving the path on the way."""
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@numba.njit(cache=cache.ON_DISK, nogil=True, error_model="numpy")
def _elevated(z_min, rows, cols, offsets, step_m, cell_area_m2, max_area_m2, small_area_m2, top,
              small):  # pragma: no cover - compiled
    """``top`` and ``small`` (bool ``(rows * cols,)``, False on entry) of the lowest heights
    ``z_min`` (float64 ``(rows * cols,)``, m, +inf without ground): the graph's masks."""
    n = rows * cols
    parent = np.arange(n)
    # The steps, (lower cell, upper cell): kept in the sweep that links, and read once the
    # components are known.
    lower = np.empty(64, np.int64)
    upper = np.empty(64, np.int64)
    steps = 0
    for r in range(rows):
        for c in range(cols):
            cell = r * cols + c
            za = z_min[cell]
            if not np.isfinite(za):
                continue
            ra = -1  # the cell's root, found once: only this loop's unions move it
            for k in range(offsets.shape[0]):
                rr, cc = r + offsets[k, 0], c + offsets[k, 1]
                if rr >= rows or cc < 0 or cc >= cols:
                    continue
                nb = rr * cols + cc
                zb = z_min[nb]
                if not np.isfinite(zb):
                    continue
                dz = zb - za
                if abs(dz) <= step_m:
                    if ra < 0:
                        ra = _root(parent, cell)
                    rb = _root(parent, nb)
                    if ra != rb:
                        parent[max(ra, rb)] = min(ra, rb)
                        ra = min(ra, rb)
                elif dz > 0 or dz < 0:
                    if steps == lower.shape[0]:  # grown by doubling
                        lower = np.concatenate((lower, np.empty(steps, np.int64)))
                        upper = np.concatenate((upper, np.empty(steps, np.int64)))
                    lower[steps], upper[steps] = (cell, nb) if dz > 0 else (nb, cell)
                    steps += 1
    size = np.zeros(n, np.int64)
    for cell in range(n):
        if np.isfinite(z_min[cell]):
            root = _root(parent, cell)
            parent[cell] = root  # from here on every cell's parent is its root
            size[root] += 1
    rises = np.zeros(n, np.bool_)
    drops = np.zeros(n, np.bool_)
    for j in range(steps):
        lo, up = parent[lower[j]], parent[upper[j]]
        if lo != up:  # a step within a component is no step between components
            rises[lo] = True
            drops[up] = True
    for cell in range(n):
        if np.isfinite(z_min[cell]):
            root = parent[cell]
            area_m2 = np.float64(size[root]) * cell_area_m2
            top[cell] = drops[root] and not rises[root] and area_m2 <= max_area_m2
            small[cell] = area_m2 <= small_area_m2


@numba.njit(cache=cache.ON_DISK, nogil=True, error_model="numpy")
def lowest_ground(xyz, rows, ix, iy, ix0, iy0, cols, cell_of, z, z_min):  # pragma: no cover - compiled
    """For the points ``rows`` of ``xyz`` in turn, with their cells' columns ``ix`` and rows ``iy``
    (int64, as :func:`ground_rows` lists them): its flat cell into ``cell_of``, its float64 height
    into ``z``, and the lowest into ``z_min`` (+inf on entry), as ``np.minimum.at`` keeps it: of two
    equal heights (0 and -0), the later."""
    for j in range(rows.shape[0]):
        key = (iy[j] - iy0) * cols + (ix[j] - ix0)
        k = rows[j]
        cell_of[j] = key
        zk = np.float64(xyz[k, 2])
        z[j] = zk
        low = z_min[key]
        if not (low < zk or np.isnan(low)):
            z_min[key] = zk


@numba.njit(cache=cache.ON_DISK, nogil=True, error_model="numpy")
def ground_rows(xyz, ground, cell, height_cell, rows, ix, iy, bounds):  # pragma: no cover - compiled
    """How many ``ground`` rows of ``xyz`` there are; their indices to the front of ``rows``, their
    cells' columns and rows (``floor(x / cell)``) to the front of ``ix`` and ``iy`` (int64
    ``(N,)`` each: the grid's pass reads them, not the points again), and into ``bounds`` (int64
    ``(8,)``) the range of those columns and rows (min, max, then y's), then the same of
    ``height_cell`` cells; both sides of the points' dtype."""
    n = 0
    for k in range(xyz.shape[0]):
        if not ground[k]:
            continue
        x, y = xyz[k, 0], xyz[k, 1]
        cx, cy = np.int64(np.floor(x / cell)), np.int64(np.floor(y / cell))
        hx, hy = np.int64(np.floor(x / height_cell)), np.int64(np.floor(y / height_cell))
        if n == 0:
            bounds[0] = bounds[1] = cx
            bounds[2] = bounds[3] = cy
            bounds[4] = bounds[5] = hx
            bounds[6] = bounds[7] = hy
        else:
            bounds[0], bounds[1] = min(bounds[0], cx), max(bounds[1], cx)
            bounds[2], bounds[3] = min(bounds[2], cy), max(bounds[3], cy)
            bounds[4], bounds[5] = min(bounds[4], hx), max(bounds[5], hx)
            bounds[6], bounds[7] = min(bounds[6], hy), max(bounds[7], hy)
        rows[n] = k
        ix[n] = cx
        iy[n] = cy
        n += 1
    return n


@numba.njit(cache=cache.ON_DISK, nogil=True, error_model="numpy")
def take_off_tops(g, cell_of, z, z_min, top, small, step_m, ground, fragment):  # pragma: no cover - compiled
    """For the ground rows ``g`` (int64 ``(G,)``) in turn, with their cells ``cell_of`` and float64
    heights ``z``: off ``ground`` (bool ``(N,)``, in place) in a ``top`` cell or more than
    ``step_m`` above their cell's lowest ``z_min``; into ``fragment`` (bool ``(N,)``, False on
    entry) when still ground in a ``small`` cell. Whether any went into ``fragment``."""
    any_fragment = False
    for j in range(g.shape[0]):
        k, cell = g[j], cell_of[j]
        if top[cell] or z[j] > z_min[cell] + step_m:
            ground[k] = False
        if small[cell] and ground[k]:
            fragment[k] = True
            any_fragment = True
    return any_fragment


@numba.njit(cache=cache.ON_DISK, nogil=True, error_model="numpy")
def take_off_bases(xyz, hag, fragment, cell, ix0, iy0, rows, cols, g, cell_of, z, z_min, step, obstacle_min,
                   obstacle_max, base_tol_m, ground, occupied):  # pragma: no cover - compiled
    """The refinement's last labels, in place on ``ground`` (bool ``(N,)``), from the heights
    ``hag`` (float32 ``(N,)``) of ``xyz`` (``(N, 3)``, the dtype of ``cell``): off a ``fragment``
    more than ``step`` (float32) above the ground; the cells of the grid (``ix0``, ``iy0``,
    ``rows``, ``cols``) holding a point that is not ground, from ``obstacle_min`` to
    ``obstacle_max`` (float32) high, into ``occupied`` (bool ``(rows * cols,)``, False on entry);
    then, of the ground rows ``g`` with their cells ``cell_of`` and float64 heights ``z``, off
    those in an occupied cell more than ``base_tol_m`` above its lowest ``z_min``. Whether any
    base went."""
    for k in range(xyz.shape[0]):
        h = hag[k]
        if fragment[k] and h > step:
            ground[k] = False
        if not ground[k] and h >= obstacle_min and h <= obstacle_max:
            c = np.int64(np.floor(xyz[k, 0] / cell)) - ix0
            r = np.int64(np.floor(xyz[k, 1] / cell)) - iy0
            if c >= 0 and c < cols and r >= 0 and r < rows:
                occupied[r * cols + c] = True
    any_base = False
    for j in range(g.shape[0]):
        k, key = g[j], cell_of[j]
        if ground[k] and occupied[key] and z[j] > z_min[key] + base_tol_m:
            ground[k] = False
            any_base = True
    return any_base


def elevated_cells(z_min: np.ndarray, rows: int, cols: int, cell_m: float, step_m: float, max_area_m2: float,
                   small_area_m2: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`slopemap.segment.refine.elevated_cells` of a grid's lowest heights, compiled.

    Args:
        z_min: float64 ``(rows * cols,)``, m, the lowest ground height per cell, +inf without ground.
        rows, cols: the grid's shape. cell_m: its cell side, m.
        step_m, max_area_m2, small_area_m2: as the refinement's.

    Returns:
        Two bool ``(rows * cols,)`` masks, the tops and the small components' cells.
    """
    top = np.zeros(rows * cols, np.bool_)
    small = np.zeros(rows * cols, np.bool_)
    _elevated(np.ascontiguousarray(z_min, np.float64), rows, cols, _OFFSETS, float(step_m), float(cell_m) ** 2,
              float(max_area_m2), float(small_area_m2), top, small)
    return top, small


def warm_up() -> None:
    """Compile (or load from the on-disk cache) before the first raw cloud needs it."""
    elevated_cells(np.array([0.0, np.inf, 1.0, 0.1]), 2, 2, 0.3, 0.5, 10.0, 1.0)
    for dtype in (np.float32, np.float64):
        for writable in (True, False):
            xyz = np.array([[0.5, 0.5, 0.0], [3.0, 0.5, 1.0]], dtype)
            xyz.setflags(write=writable)
            lowest_ground(xyz, np.arange(2), np.arange(2), np.zeros(2, np.int64), 0, 0, 4, np.zeros(2, np.int64),
                          np.zeros(2), np.full(4, np.inf))
            ground_rows(xyz, np.array([True, False]), dtype(0.3), dtype(1.0), np.zeros(2, np.int64),
                        np.zeros(2, np.int64), np.zeros(2, np.int64), np.zeros(8, np.int64))
            take_off_bases(xyz, np.zeros(2, np.float32), np.zeros(2, np.bool_), dtype(1.0), 0, 0, 2, 2,
                           np.arange(2), np.zeros(2, np.int64), np.zeros(2), np.zeros(4), np.float32(0.5),
                           np.float32(0.3), np.float32(np.inf), 0.1, np.ones(2, np.bool_), np.zeros(4, np.bool_))
    take_off_tops(np.arange(2), np.zeros(2, np.int64), np.zeros(2), np.zeros(4), np.zeros(4, np.bool_),
                  np.zeros(4, np.bool_), 0.5, np.ones(2, np.bool_), np.zeros(2, np.bool_))
