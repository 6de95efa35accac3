"""The paper's line hole fill as one compiled sweep over the grid (numba), bit for bit the numpy
path's (:func:`slopemap.core.stages.fill_holes`).

The numpy path finds each hole's nearest filled cells along its row and column with OpenCV's
one-sided min and max filters, then gathers and interpolates with fancy indexing; at 1M cells the
gathers and the temporaries dominate. Here a sweep down the columns takes each cell's distance to
the next filled cell below it, and a sweep along the rows keeps the last filled index seen along
each row and each column and interpolates in the same loop, in float32 and in the numpy path's
order of operations, so the two agree to the bit (``tests/property/test_compiled_kernels.py``).
Both sweeps split over threads (by range of columns, then of rows) with the same bits
(:mod:`.split`). Their row buffers are the kernels' own and they read whole 1-D rows: numba then
compiles their selects to vector code, which it did not for buffers passed in (any argument may
be another) or for loops over the 2-D grid.
"""

from __future__ import annotations

import cv2
import numba
import numpy as np

from slopemap.compiled import cache, split

#: Distance that stands for "no filled cell in reach": beyond any window side the fill accepts
#: (at most 2**14 - 1), and within int16 for the column distances.
_FAR = 1 << 14


@numba.njit(cache=cache.ON_DISK, nogil=True, error_model="numpy")
def _after_in_columns(valid8, after_c, col0, col1):  # pragma: no cover - compiled
    """For the columns ``col0:col1``: each cell's distance down its column to the nearest valid
    cell at or after it, int16 (half the memory traffic of the one grid-sized temporary), ``_FAR``
    where none is (or it is farther: no window reaches that far). ``valid8`` is the mask as
    uint8. The distances are carried from row to row in an array of the loop's own, over whole
    1-D rows, with arithmetic in place of a select: the compiler knows no other array is that
    one, and the loop compiles to vector code (over the grid's 2-D cells it did not)."""
    rows = valid8.shape[0]
    run = np.full(col1 - col0, np.int16(_FAR - 1))
    for i in range(rows - 1, -1, -1):
        v = valid8[i, col0:col1]
        out = after_c[i, col0:col1]
        for j in range(run.shape[0]):
            d = run[j] + np.int16(1)
            d = (d if d < np.int16(_FAR) else np.int16(_FAR)) * np.int16(1 - v[j])
            run[j] = d
            out[j] = d


@numba.njit(cache=cache.ON_DISK, nogil=True, error_model="numpy")
def _fill_rows(values, valid, max_cells, new_valid, after_c, row0, row1):  # pragma: no cover - compiled
    """One pass over the rows ``row0:row1``, in place: holes of ``valid`` with a pair get their
    value in ``values`` and True in ``new_valid``; returns how many. Only cells valid before the
    pass are read (in any row) and only the range's holes are written, so the pass sees the
    previous pass's fills and none of its own, as the numpy path, and ranges may run at once.

    The distances down the columns are :func:`_after_in_columns`'; those up them are kept row by
    row in ``last_row``, which starts from the ``max_cells`` rows above the range (a valid cell
    farther up pairs with nothing). Which of a row's holes have a pair is one loop of selects
    into ``todo`` (uint8), and only those holes are visited: on a sparse map most have none, and
    a branch per cell on its pairs costs more than the selects."""
    channels, rows, cols = values.shape
    valid8 = valid.view(np.uint8)
    # Made here, not passed in: the compiler then knows no other array is one of them, and
    # compiles the loops over them to vector code.
    before_row, after_row = np.empty(cols, np.int32), np.empty(cols, np.int32)
    last_row = np.full(cols, -_FAR, np.int32)
    todo = np.empty(cols, np.uint8)
    for i in range(max(row0 - 1 - max_cells, 0), row0):
        v = valid8[i]
        for j in range(cols):
            last_row[j] = i if v[j] else last_row[j]
    filled = 0
    for i in range(row0, row1):
        v = valid8[i]
        ac_row = after_c[i]
        last = -_FAR
        for j in range(cols):
            last = j if v[j] else last
            before_row[j] = j - last
        nxt = cols + _FAR
        for j in range(cols - 1, -1, -1):
            nxt = j if v[j] else nxt
            after_row[j] = nxt - j
        # Which holes have a pair, and the rows' last valid cells: selects over whole 1-D rows,
        # no branch, so that the loop compiles to vector code.
        some = 0
        for j in range(cols):
            bc = i - last_row[j]
            ac = np.int32(ac_row[j])
            pair = (before_row[j] <= max_cells) & (after_row[j] <= max_cells) | (bc <= max_cells) & (ac <= max_cells)
            t = np.uint8(pair) & (np.uint8(1) - v[j])
            todo[j] = t
            some += t
            last_row[j] = i if v[j] else last_row[j]
        if some == 0:
            continue
        for j in range(cols):
            if todo[j] == 0:
                continue
            br, ar = before_row[j], after_row[j]
            bc, ac = i - last_row[j], np.int32(after_c[i, j])
            row_ok = br <= max_cells and ar <= max_cells
            col_ok = bc <= max_cells and ac <= max_cells
            filled += 1
            new_valid[i, j] = True
            span_r = np.float32(br + ar)
            span_c = np.float32(bc + ac)
            t_r = np.float32(br) / span_r
            t_c = np.float32(bc) / span_c
            if row_ok and col_ok:  # weights 1 / span, as (v_r s_c + v_c s_r) / (s_r + s_c)
                for c in range(channels):
                    vb = values[c, i, j - br]
                    v_row = (values[c, i, j + ar] - vb) * t_r + vb
                    vb = values[c, i - bc, j]
                    v_col = (values[c, i + ac, j] - vb) * t_c + vb
                    values[c, i, j] = (v_row * span_c + v_col * span_r) / (span_r + span_c)
            elif row_ok:
                for c in range(channels):
                    vb = values[c, i, j - br]
                    values[c, i, j] = (values[c, i, j + ar] - vb) * t_r + vb
            else:
                for c in range(channels):
                    vb = values[c, i - bc, j]
                    values[c, i, j] = (values[c, i + ac, j] - vb) * t_c + vb
    return filled


def fill_holes(values: np.ndarray, valid: np.ndarray, *, max_cells: int, passes: int = 2,
               threads: split.Threads = split.ONE):
    """:func:`slopemap.core.stages.fill_holes`, compiled: same arguments, same result to the bit.

    ``threads`` splits each pass (the column distances by range of columns, then the fill by
    range of rows); the same bits however split."""
    single = values.ndim == 2
    stack = values[None] if single else values
    channels, rows, cols = stack.shape
    if max(rows, cols) > 2**14 - 1:
        raise ValueError(f"fill_holes takes at most {2**14 - 1} cells a side, got {rows} x {cols}")
    max_cells = min(max_cells, max(rows, cols))
    mask = np.ascontiguousarray(valid, bool).copy()
    # Only valid cells are ever read; holes start at 0, so that those left unfilled are 0.
    out = np.zeros((channels, rows, cols), np.float32)
    for c in range(channels):
        cv2.copyTo(np.ascontiguousarray(stack[c], np.float32), mask.view(np.uint8), out[c])
    col_parts, row_parts = threads.ranges(cols, rows * cols, 4), threads.ranges(rows, rows * cols, 4)
    after_c = np.empty((rows, cols), np.int16)
    for _ in range(passes if max_cells >= 1 else 0):
        if mask.all() or not mask.any():
            break
        new_mask = mask.copy()
        threads.run(_after_in_columns, [(mask.view(np.uint8), after_c, c0, c1) for c0, c1 in col_parts])
        filled = threads.run(_fill_rows, [(out, mask, max_cells, new_mask, after_c, r0, r1) for r0, r1 in row_parts])
        if sum(filled) == 0:
            break
        mask = new_mask
    return (out[0] if single else out), mask


def warm_up() -> None:
    """Compile (or load from the on-disk cache) before the first real cloud needs it."""
    grid = np.zeros((2, 4, 4), np.float32)
    known = np.zeros((4, 4), bool)
    known[0, 0] = known[3, 3] = True
    for threads in (split.ONE, split.Threads(2, min_cells=0)):  # whole and split
        fill_holes(grid, known, max_cells=3, threads=threads)
        fill_holes(grid[0], known, max_cells=3, threads=threads)
