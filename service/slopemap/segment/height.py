"""Heights above the ground of non-ground points, from the ground points of the same cloud.

The ground height is estimated on a coarse square grid (``cell_m``, about 1 m): the mean z of
the ground points in each cell (they lie within ``th_dist`` of the segmentation's planes). Cells without ground (under
a parked car, behind a wall) take the mean of their known 8-neighbours, one ring of cells per
pass, out to ``fill_m``. A point's height above ground is its z less its cell's ground height.
On a grade g the estimate is off by up to ``g * cell_m / 2`` (15 cm on a lethal 16.7 deg slope
with 1 m cells): enough to tell a 0.3 m obstacle from the ground, not to measure a curb.

The passes over the points, and the mean and the fill of the small grid, are compiled
(:mod:`slopemap.compiled.heights`, the same bits as the numpy and OpenCV path kept for other dtypes).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

#: Largest ground-height grid, cells (32 MB of float64).
MAX_CELLS = 4_000_000
#: The 8 neighbours of a cell, each weighing 1.
_RING = np.array([[1.0, 1.0, 1.0], [1.0, 0.0, 1.0], [1.0, 1.0, 1.0]])


def finite_rows(xyz: np.ndarray) -> np.ndarray:
    """bool ``(N,)``: rows of ``xyz`` (``(N, 3)``) whose three coordinates are finite.

    Three column tests, not ``np.isfinite(xyz).all(axis=1)``: numpy's reduction along rows of
    three is far slower than the tests themselves, and a cloud is tested more than once.
    """
    return np.isfinite(xyz[:, 0]) & np.isfinite(xyz[:, 1]) & np.isfinite(xyz[:, 2])


def ground_height_grid(xy_ground: np.ndarray, z_ground: np.ndarray, cell_m: float, pad_cells: int
                       ) -> tuple[np.ndarray, int, int]:
    """Mean ground height per cell over the ground points' bounding box, padded by ``pad_cells``.

    Args:
        xy_ground: float ``(G, 2)``, m; z_ground: float ``(G,)``, m (G >= 1).
        cell_m: cell side, m. pad_cells: cells added round the box (for the fill).

    Returns:
        ``(height (rows, cols) float64 m, NaN where no ground point falls, ix0, iy0)``: cell
        ``[r, c]`` covers ``[(ix0 + c) cell_m, +cell_m) x [(iy0 + r) cell_m, +cell_m)``.
    """
    ij = np.floor(xy_ground / cell_m).astype(np.int64)
    ix0, iy0 = int(ij[:, 0].min()) - pad_cells, int(ij[:, 1].min()) - pad_cells
    cols = int(ij[:, 0].max()) + pad_cells + 1 - ix0
    rows = int(ij[:, 1].max()) + pad_cells + 1 - iy0
    if rows * cols > MAX_CELLS:
        raise ValueError(f"the ground points span {cols} x {rows} cells of {cell_m} m, more than "
                         f"{MAX_CELLS}; use a coarser height cell or a shorter range")
    key = (ij[:, 1] - iy0) * cols + (ij[:, 0] - ix0)
    # A mean, not a median: the segmentation's ground points already lie within a few cm of a
    # plane, and a sort-based median costs as much as the segmentation itself.
    count = np.bincount(key, minlength=rows * cols)
    total = np.bincount(key, weights=z_ground, minlength=rows * cols)
    with np.errstate(invalid="ignore", divide="ignore"):
        height = np.where(count > 0, total / count, np.nan)
    return height.reshape(rows, cols), ix0, iy0


def fill_from_neighbours(height: np.ndarray, passes: int) -> np.ndarray:
    """``height`` (rows, cols) with NaN cells given the mean of their known 8-neighbours, ``passes``
    times (each pass sees the fills of the one before); cells still without a neighbour stay NaN."""
    h = height.copy()
    for _ in range(passes):
        empty = np.isnan(h)
        if not empty.any():
            break
        known = (~empty).astype(np.float64)
        # Sums over the 8 neighbours (the centre weighs 0), nothing beyond the edge.
        total = cv2.filter2D(np.where(empty, 0.0, h), -1, _RING, borderType=cv2.BORDER_CONSTANT)
        n = cv2.filter2D(known, -1, _RING, borderType=cv2.BORDER_CONSTANT)
        take = empty & (n > 0.5)
        if not take.any():
            break
        h[take] = total[take] / n[take]
    return h


def ground_span(xyz: np.ndarray, ground: np.ndarray, cell_m: float) -> tuple[int, int, int, int] | None:
    """``(ix_min, ix_max, iy_min, iy_max)``: the columns and rows of the ``cell_m`` cells (m) the
    ``ground`` points (bool ``(N,)``) of ``xyz`` (float ``(N, 3)``, m) fall in, for
    :func:`height_above_ground`'s ``span``; None without ground or for a dtype the compiled passes
    do not take."""
    xyz = np.asarray(xyz)
    dtype = np.result_type(xyz.dtype, cell_m)
    if dtype not in (np.float32, np.float64):
        return None
    from slopemap.compiled import heights

    n, ix_min, ix_max, iy_min, iy_max = heights.ground_bounds(np.ascontiguousarray(xyz, dtype),
                                                              np.ascontiguousarray(ground, np.bool_),
                                                              dtype.type(cell_m))
    return None if n == 0 else (int(ix_min), int(ix_max), int(iy_min), int(iy_max))


def height_above_ground(xyz: np.ndarray, ground: np.ndarray, *, cell_m: float = 1.0,
                        fill_m: float = 4.0, span: tuple[int, int, int, int] | None = None) -> np.ndarray:
    """Height above the local ground of every point, m.

    Args:
        xyz: float ``(N, 3)``, m, z up (any frame in which the ground is roughly level).
        ground: bool ``(N,)``, True for ground points.
        cell_m: side of the ground-height grid, m. fill_m: how far empty cells borrow, m.
        span: :func:`ground_span` of points that hold these ground points (of a segmentation's
            labels before they were refined, say), to save a pass over the points: the heights
            are the same, as a cell farther than ``fill_m`` from every ground point stays unknown.

    Returns:
        float32 ``(N,)``: 0 on ground points, z less the ground height of the point's cell on the
        others, NaN for non-finite points and where no ground is known within ``fill_m``.
    """
    xyz = np.asarray(xyz)
    # The dtype numpy divides the points by the cell side in: the compiled passes take it.
    dtype = np.result_type(xyz.dtype, cell_m)
    if dtype not in (np.float32, np.float64):
        return _height_above_ground_numpy(xyz, ground, cell_m=cell_m, fill_m=fill_m)
    # numba loads with the first raw cloud, not with the configuration that names this package.
    from slopemap.compiled import heights

    out = np.full(len(xyz), np.nan, dtype=np.float32)
    pts = np.ascontiguousarray(xyz, dtype)
    ground = np.ascontiguousarray(ground, np.bool_)
    cell = dtype.type(cell_m)
    passes = int(math.ceil(fill_m / cell_m))
    if span is not None and not ground.any():
        return out
    if span is None or _cells(span, passes) > MAX_CELLS:  # too wide a span: the ground's own, or the error
        n, ix_min, ix_max, iy_min, iy_max = heights.ground_bounds(pts, ground, cell)
        if n == 0:
            return out
        span = (int(ix_min), int(ix_max), int(iy_min), int(iy_max))
    ix_min, ix_max, iy_min, iy_max = span
    ix0, iy0 = ix_min - passes, iy_min - passes
    cols = ix_max + passes + 1 - ix0
    rows = iy_max + passes + 1 - iy0
    if rows * cols > MAX_CELLS:
        raise ValueError(f"the ground points span {cols} x {rows} cells of {cell_m} m, more than "
                         f"{MAX_CELLS}; use a coarser height cell or a shorter range")
    count = np.zeros(rows * cols, np.int64)
    total = np.zeros(rows * cols, np.float64)
    heights.ground_sums(pts, ground, cell, ix0, iy0, cols, count, total)
    grid = np.empty((rows, cols), np.float64)
    heights.filled_means(count, total, passes, grid)
    heights.heights_over(pts, ground, cell, ix0, iy0, grid, out)
    return out


def _cells(span: tuple[int, int, int, int], passes: int) -> int:
    """Cells of the grid over ``span`` (``(ix_min, ix_max, iy_min, iy_max)``) padded by ``passes``."""
    ix_min, ix_max, iy_min, iy_max = span
    return (ix_max - ix_min + 1 + 2 * passes) * (iy_max - iy_min + 1 + 2 * passes)


def _height_above_ground_numpy(xyz: np.ndarray, ground: np.ndarray, *, cell_m: float, fill_m: float
                               ) -> np.ndarray:
    """:func:`height_above_ground` in numpy, for points of a dtype the compiled passes do not take."""
    out = np.full(len(xyz), np.nan, dtype=np.float32)
    out[ground] = 0.0
    if not ground.any():
        return out
    passes = int(math.ceil(fill_m / cell_m))
    g = np.compress(ground, xyz, axis=0)  # a row gather, several times faster than xyz[ground]
    grid, ix0, iy0 = ground_height_grid(g[:, :2], g[:, 2], cell_m, passes)
    grid = fill_from_neighbours(grid, passes)
    rows, cols = grid.shape
    other = np.flatnonzero(~ground & finite_rows(xyz))
    p = np.take(xyz, other, axis=0)
    c = np.floor(p[:, 0] / cell_m).astype(np.int64) - ix0
    r = np.floor(p[:, 1] / cell_m).astype(np.int64) - iy0
    inside = (c >= 0) & (c < cols) & (r >= 0) & (r < rows)
    # Off the grid reads a NaN cell appended to it (the NaN the output starts with): one gather
    # and one scatter over the points, not one boolean selection per array.
    cell = np.where(inside, r * cols + c, rows * cols)
    ground_m = np.append(grid.ravel(), np.nan)
    out[other] = (p[:, 2] - ground_m[cell]).astype(np.float32)
    return out
