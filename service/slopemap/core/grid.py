"""The rolling, world-anchored window: integer origin, whole-cell moves, never resampled.

Cell ``(ix, iy)`` of the world lattice covers ``[ix*r, (ix+1)*r) x [iy*r, (iy+1)*r)``. A window of
N x N cells with integer origin ``(ix0, iy0)`` stores cell ``(ix, iy)`` at ``[iy - iy0, ix - ix0]``.
"""

from __future__ import annotations

import math

import numpy as np


def cell_index(coord_m: float, resolution_m: float) -> int:
    """World lattice index of the cell holding ``coord_m``: ``floor(coord_m / r)``."""
    return math.floor(coord_m / resolution_m)


def centred_origin(x_m: float, y_m: float, resolution_m: float, cells: int) -> tuple[int, int]:
    """Origin ``(ix0, iy0)`` that puts the cell holding ``(x_m, y_m)`` at index ``cells // 2``."""
    half = cells // 2
    return cell_index(x_m, resolution_m) - half, cell_index(y_m, resolution_m) - half


def shift_window(array: np.ndarray, dx_cells: int, dy_cells: int, fill: float | int | bool) -> np.ndarray:
    """The window moved by ``(dx, dy)`` cells: ``out[r, c] = array[r + dy, c + dx]`` where that exists.

    ``dx = new_ix0 - old_ix0``. Retained cells keep their values bit for bit; cells that enter
    hold ``fill``. Returns a new array of the same shape and dtype (``array`` when no move).
    Works on the last two axes, so a stack ``(C, H, W)`` moves as one.
    """
    if dx_cells == 0 and dy_cells == 0:
        return array
    out = np.full_like(array, fill)
    rows, cols = array.shape[-2:]
    if abs(dx_cells) >= cols or abs(dy_cells) >= rows:
        return out
    src_r = slice(max(dy_cells, 0), rows + min(dy_cells, 0))
    dst_r = slice(max(-dy_cells, 0), rows + min(-dy_cells, 0))
    src_c = slice(max(dx_cells, 0), cols + min(dx_cells, 0))
    dst_c = slice(max(-dx_cells, 0), cols + min(-dx_cells, 0))
    out[..., dst_r, dst_c] = array[..., src_r, src_c]
    return out


def cell_distances(origin_ix: int, origin_iy: int, shape: tuple[int, int], resolution_m: float,
                   x_m: float, y_m: float) -> np.ndarray:
    """Distance, m, from ``(x_m, y_m)`` to every cell centre: float32 ``shape``."""
    rows, cols = shape
    dx = ((origin_ix + np.arange(cols) + 0.5) * resolution_m - x_m).astype(np.float32, copy=False)
    dy = ((origin_iy + np.arange(rows) + 0.5) * resolution_m - y_m).astype(np.float32, copy=False)
    # sqrt of a broadcast sum, in place: several times cheaper than np.hypot on the full grid
    squared = (dy * dy)[:, None] + (dx * dx)[None, :]
    return np.sqrt(squared, out=squared)
