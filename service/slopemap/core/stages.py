"""Per-cloud stages: binning, line hole filling, masked smoothing, Sobel gradient.

All grids are ``(H, W)`` float32 (value) with a separate ``(H, W)`` bool mask (valid); values
under an invalid mask are unspecified and never read. Row = y, row 0 at the smallest y.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import cv2
import numpy as np

from slopemap.core import ops

#: cv2.Sobel(ksize=3) returns this many times ``r`` times the gradient: 2 (central difference)
#: x 4 (the 1-2-1 smoothing weights). dh/dx = Sx / (SOBEL_DIVISOR * r).
SOBEL_DIVISOR = 8.0

_KERNEL_3X3 = np.ones((3, 3), np.uint8)


@dataclasses.dataclass(frozen=True)
class Binned:
    """Per-cell means of one cloud.

    Attributes:
        height: ``(H, W)`` float32 mean z, m (eq. 1); NaN where empty.
        roughness: ``(H, W)`` float32 mean roughness, or None when the cloud has none.
        valid: ``(H, W)`` bool, cells with at least ``min_points`` points.
        count: ``(H, W)`` int64 points per cell.
        points_nonfinite: points dropped for a non-finite coordinate or roughness.
        points_outside: finite points dropped for falling outside the window.
        channels: ``(C, H, W)`` float32, height then roughness if any; ``height`` and
            ``roughness`` are views of it.
        spread_m: ``(H, W)`` float32 standard deviation of z in each cell, m (0 with one point,
            NaN where empty); None when not computed.
    """

    height: np.ndarray
    roughness: np.ndarray | None
    valid: np.ndarray
    count: np.ndarray
    points_nonfinite: int
    points_outside: int
    channels: np.ndarray
    spread_m: np.ndarray | None = None


def spread_of(count: np.ndarray, z_sum: np.ndarray, z2_sum: np.ndarray) -> np.ndarray:
    """float32 standard deviation of z per cell from float64 ``count``, sum and sum of squares."""
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = z_sum / count
        return np.sqrt(np.maximum(z2_sum / count - mean * mean, 0.0)).astype(np.float32)


def mixed_cells(binned: Binned, max_step_m: float) -> np.ndarray:
    """Cells whose points spread too far up and down to be one surface: a wild return among
    ground returns (its mean would be neither), or an object's side.

    Parameters
    ----------
    binned : Binned
        One cloud's cells, with ``spread_m``.
    max_step_m : float
        The spike step, m: a cell whose z has a standard deviation above half of it (a uniform
        spread over 1.7 of it) is mixed. 0 turns the test off.

    Returns
    -------
    ndarray, shape (H, W), bool
        The mixed cells (none when ``spread_m`` is None).
    """
    if max_step_m <= 0 or binned.spread_m is None:
        return np.zeros(binned.valid.shape, bool)
    with np.errstate(invalid="ignore"):
        return binned.valid & (binned.spread_m > np.float32(max_step_m / 2))


#: A wild return may fill this many neighbouring cells (a burst of rain or a retro-reflector's ghost
#: spans a few): a cell counts as standing out even when the rest of such a cluster stands with it...
SPIKE_CLUSTER_CELLS = 3
#: ... when at least this many observed neighbours lie that far below (or above) it, on more sides
#: than the corner of a steep slope's edge has.
SPIKE_CLUSTER_NEIGHBOURS = 8


def spike_candidates(height: np.ndarray, valid: np.ndarray, max_step_m: float, radius_cells: int = 2) -> np.ndarray:
    """Observed cells with an observed cell more than ``max_step_m`` below or above them within
    ``radius_cells``: the only cells :func:`spike_cells` looks at one by one.

    Parameters
    ----------
    height : ndarray, shape (H, W), float32
        Per-cell height, m; NaN where nothing was observed.
    valid : ndarray, shape (H, W), bool
        Observed cells.
    max_step_m : float
        The step, m, > 0; compared in float32, as the heights are.
    radius_cells : int
        Half the side of the square neighbourhood, cells.

    Returns
    -------
    ndarray, shape (H, W), bool
    """
    side = 2 * radius_cells + 1
    square = np.ones((side, side), np.uint8)
    h = height.astype(np.float32, copy=False)
    # fmax/fmin turn NaN (unobserved) into the value no extreme picks; the square, the cell included,
    # keeps OpenCV on its fast separable path.
    top = cv2.dilate(np.fmax(h, np.float32(-np.inf)), square)
    bottom = cv2.erode(np.fmin(h, np.float32(np.inf)), square)
    with np.errstate(invalid="ignore", over="ignore"):  # unobserved squares: inf - inf
        return valid & ((h - bottom > max_step_m) | (top - h > max_step_m))


def spike_verdicts(height: np.ndarray, valid: np.ndarray, candidates: np.ndarray, max_step_m: float,
                   radius_cells: int) -> np.ndarray:
    """Which ``candidates`` (bool ``(H, W)``) :func:`spike_cells` calls spikes, each tested on its
    own against the observed cells round it; ``height`` float32 ``(H, W)``, m, the others as
    :func:`spike_cells` takes them. Returns bool ``(H, W)``."""
    h = height.astype(np.float32, copy=False)
    spikes = np.zeros(valid.shape, bool)
    rows, cols = np.nonzero(candidates)
    d = np.arange(-radius_cells, radius_cells + 1)
    dr, dc = (a.ravel() for a in np.meshgrid(d, d, indexing="ij"))
    ring = (dr != 0) | (dc != 0)
    r2, c2 = rows[:, None] + dr[ring][None], cols[:, None] + dc[ring][None]
    inside = (r2 >= 0) & (r2 < h.shape[0]) & (c2 >= 0) & (c2 < h.shape[1])
    r2, c2 = np.clip(r2, 0, h.shape[0] - 1), np.clip(c2, 0, h.shape[1] - 1)
    seen = inside & valid[r2, c2]
    around = h[r2, c2]
    mine = h[rows, cols][:, None]
    seen_n = seen.sum(axis=1)
    step = np.float32(max_step_m)
    below = (seen & (around < mine - step)).sum(axis=1)
    above = (seen & (around > mine + step)).sum(axis=1)
    allowed = SPIKE_CLUSTER_CELLS - 1
    many = SPIKE_CLUSTER_NEIGHBOURS
    hit = (seen_n > 0) & ((below == seen_n) | (above == seen_n)
                          | ((below >= many) & (seen_n - below <= allowed))
                          | ((above >= many) & (seen_n - above <= allowed)))
    spikes[rows[hit], cols[hit]] = True
    return spikes


def spike_cells(height: np.ndarray, valid: np.ndarray, max_step_m: float, radius_cells: int = 2, *,
                candidates_of: Callable[..., np.ndarray] = spike_candidates,
                verdicts_of: Callable[..., np.ndarray] = spike_verdicts) -> np.ndarray:
    """Observed cells that stand out of their neighbourhood: wild returns, not ground.

    Parameters
    ----------
    height : ndarray, shape (H, W), float32
        Per-cell height, m; NaN where nothing was observed, as :class:`Binned` has it.
    valid : ndarray, shape (H, W), bool
        Observed cells (those with a finite height).
    max_step_m : float
        How far, m, a cell may rise above (or sink below) the observed cells within
        ``radius_cells`` of it. 0 turns the test off.
    radius_cells : int
        Half the side of the square neighbourhood, cells.
    candidates_of : callable
        :func:`spike_candidates`, or a twin of it that gives the same bits (a ``Kernels`` set's).
    verdicts_of : callable
        :func:`spike_verdicts`, or a twin of it that gives the same bits.

    Returns
    -------
    ndarray, shape (H, W), bool
        The cells more than ``max_step_m`` above (below) every observed neighbour, or every one
        but the ``SPIKE_CLUSTER_CELLS - 1`` others of a wild cluster when at least
        ``SPIKE_CLUSTER_NEIGHBOURS`` lie that far below (above). A cell with no observed neighbour
        is never one: nothing says it is wrong. On a slope every cell has neighbours uphill and
        downhill, and at a step edge its own side, so only a peak or pit of a few cells is a spike.
    """
    if max_step_m <= 0:
        return np.zeros(valid.shape, bool)
    h = height.astype(np.float32, copy=False)
    # Only a cell with a neighbour more than the step below or above it is looked at cell by cell.
    candidates = candidates_of(h, valid, max_step_m, radius_cells)
    if not candidates.any():  # the usual cloud: cheaper than finding no index
        return np.zeros(valid.shape, bool)
    return verdicts_of(h, valid, candidates, max_step_m, radius_cells)


def without_cells(binned: Binned, cells: np.ndarray) -> Binned:
    """``binned`` with ``cells`` (bool ``(H, W)``) empty, as if no point had fallen in them."""
    if not cells.any():
        return binned
    channels = binned.channels.copy()
    channels[:, cells] = np.nan
    count = binned.count.copy()
    count[cells] = 0
    return dataclasses.replace(binned, height=channels[0], roughness=channels[1] if binned.roughness is not None
                               else None, valid=binned.valid & ~cells, count=count, channels=channels)


def bin_points(xyz: np.ndarray, roughness: np.ndarray | None, *, origin_ix: int, origin_iy: int,
               shape: tuple[int, int], resolution_m: float, min_points: int = 1) -> Binned:
    """Mean height and roughness per cell of the points ``xyz`` ``(N, 3)`` (map frame, m).

    ``roughness`` is ``(N,)`` or None. Non-finite points and points outside the window are
    dropped and counted. Float32 or float64 input; the grids are float32.
    """
    xyz = np.asarray(xyz)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise ValueError(f"xyz must be shaped (N, 3), got {xyz.shape}")
    if roughness is not None and np.shape(roughness) != (xyz.shape[0],):
        raise ValueError(f"roughness must be shaped ({xyz.shape[0]},), got {np.shape(roughness)}")
    rows, cols = shape
    n = xyz.shape[0]
    cells = rows * cols
    scale = xyz.dtype.type(1.0 / resolution_m) if xyz.dtype.kind == "f" else 1.0 / resolution_m
    # Fractional cell coordinates relative to the window. NaN fails every comparison.
    fx = xyz[:, 0] * scale
    fx -= origin_ix
    fy = xyz[:, 1] * scale
    fy -= origin_iy
    z = xyz[:, 2]
    finite_values = np.isfinite(z) if roughness is None else np.isfinite(z) & np.isfinite(roughness)
    keep = (fx >= 0) & (fx < cols) & (fy >= 0) & (fy < rows) & finite_values
    # Dropped points go to a dump row past the window instead of being compacted away: cheaper
    # than boolean indexing, and their (possibly NaN) weights only touch the dump bins.
    n_kept = int(np.count_nonzero(keep))
    if n_kept < n:
        drop = ~keep
        np.copyto(fx, 0, where=drop)
        np.copyto(fy, rows, where=drop)
    # row * cols + col; truncation is floor here (kept coordinates are >= 0).
    flat = fy.astype(np.intp)
    flat *= cols
    if fx.dtype == np.float32:
        # One pass: the sum is exact in float64 (a float32 column sits at least 6e-8 below the next
        # integer, far above float64's rounding at these magnitudes), and the cast truncates it.
        np.add(flat, fx, out=flat, casting="unsafe")
    else:  # a float64 column just below an integer would round up in the sum
        flat += fx.astype(np.intp)
    n_nonfinite = 0
    if n_kept < n:
        finite_xy = np.isfinite(xyz[:, 0]) & np.isfinite(xyz[:, 1])
        n_nonfinite = n - int(np.count_nonzero(finite_xy & finite_values))
    count = np.bincount(flat, minlength=cells + cols)[:cells]
    valid = count >= min_points

    weights = [z] if roughness is None else [z, np.asarray(roughness)]
    channels = np.empty((len(weights), cells), np.float32)
    z_sum = np.bincount(flat, weights=z, minlength=cells + cols)[:cells]
    z64 = z.astype(np.float64)
    z2_sum = np.bincount(flat, weights=z64 * z64, minlength=cells + cols)[:cells]
    with np.errstate(invalid="ignore"):  # empty cells: 0 / 0 = NaN, as wanted
        np.divide(z_sum, count, out=channels[0])
        if roughness is not None:
            np.divide(np.bincount(flat, weights=weights[1], minlength=cells + cols)[:cells], count, out=channels[1])
    spread = spread_of(count, z_sum, z2_sum).reshape(shape)
    if min_points > 1:
        channels[:, ~valid] = np.nan
    channels = channels.reshape(len(weights), rows, cols)
    height = channels[0]
    rough = None if roughness is None else channels[1]
    n_outside = n - n_kept - n_nonfinite
    return Binned(height, rough, valid.reshape(shape), count.reshape(shape), n_nonfinite, n_outside, channels,
                  spread)


_NONE_BEFORE, _NONE_AFTER = -(2**15), 2**15 - 1  # int16 "no valid cell" markers
# A side this long keeps "none" (a distance of at least 2**15 - side) beyond any reach (<= side).
_MAX_SIDE = 2**14 - 1


def _reach(valid8: np.ndarray, coord: np.ndarray, max_cells: int, axis: int):
    """Cells to the nearest valid cell at or before / at or after each cell along ``axis``.

    A one-sided max (min) filter over ``[j - max, j]`` (``[j, j + max]``) of the valid cells'
    coordinates along the axis finds the nearest valid cell in reach. int16 keeps the filters on
    OpenCV's widest vector path.

    Args:
        valid8: ``(H, W)`` uint8 0/1.
        coord: ``(H, W)`` int16, each cell's column (axis 1) or row (axis 0).

    Returns:
        ``(before, after)``, int16 ``(H, W)`` each: the distance, or more than ``max_cells``
        (at least 2**15 - 1 - side) where no valid cell is in reach.
    """
    reach = max_cells + 1
    if axis == 1:
        kernel, anchor_before = np.ones((1, reach), np.uint8), (reach - 1, 0)
    else:
        kernel, anchor_before = np.ones((reach, 1), np.uint8), (0, reach - 1)
    low = cv2.copyTo(coord, valid8, np.full(coord.shape, _NONE_BEFORE, np.int16))
    high = cv2.copyTo(coord, valid8, np.full(coord.shape, _NONE_AFTER, np.int16))
    before = cv2.dilate(low, kernel, anchor=anchor_before, borderType=cv2.BORDER_CONSTANT,
                        borderValue=_NONE_BEFORE)
    after = cv2.erode(high, kernel, anchor=(0, 0), borderType=cv2.BORDER_CONSTANT, borderValue=_NONE_AFTER)
    # Saturating int16: j - (-2**15) stays 2**15 - 1.
    return cv2.subtract(coord, before), cv2.subtract(after, coord)


def _offset(index: np.ndarray, distance: np.ndarray, stride: int) -> np.ndarray:
    """``index + distance * stride`` as intp, in place on one new array (mixed-type numpy
    arithmetic would cast on the fly at three times the cost)."""
    out = distance.astype(np.intp)
    if stride != 1:
        out *= stride
    out += index
    return out


def _interpolate(flat: np.ndarray, holes: np.ndarray, before: np.ndarray, after: np.ndarray, stride: int):
    """Linear interpolation at ``holes`` between the pair along one axis, for every channel.

    Args:
        flat: ``(C, H * W)`` float32 values.
        holes: flat indices of cells with a pair on this axis.
        before, after: ``(H * W,)`` int16 distances to the pair (see :func:`_reach`).
        stride: flat-index step along the axis (1 or W).

    Returns:
        ``(values (C, n) float32, span (n,) float32)``, span = the pair's distance apart, cells.
    """
    d_before = np.take(before, holes)
    d_after = np.take(after, holes)
    span = (d_before + d_after).astype(np.float32)
    t = np.divide(d_before, span, dtype=np.float32)  # where along the pair the hole sits
    i_before, i_after = _offset(holes, d_before, -stride), _offset(holes, d_after, stride)
    out = np.empty((flat.shape[0], holes.size), np.float32)
    for c, dst in enumerate(out):
        v_before = np.take(flat[c], i_before)
        v = np.take(flat[c], i_after)
        v -= v_before
        v *= t
        v += v_before
        dst[:] = v
    return out, span


def fill_holes(values: np.ndarray, valid: np.ndarray, *, max_cells: int, passes: int = 2):
    """The paper's line hole fill, in float, vectorised.

    For an empty cell, the nearest filled cells left and right in its row within ``max_cells``
    give a linear interpolation by distance; likewise up and down in its column. With both pairs,
    the two values are averaged, each weighted by the inverse of its pair's span. Pass k sees the
    fills of pass k-1.

    Args:
        values: ``(H, W)`` or ``(C, H, W)`` float32; channels share the mask and are filled alike.
            Values under an invalid mask are never read. H and W are at most 2**14 - 1.
        valid: ``(H, W)`` bool.
        max_cells: furthest a filled neighbour may be, in cells.
        passes: number of passes.

    Returns:
        ``(filled values, same shape as values, float32; new valid mask)``. Cells still invalid
        hold 0.
    """
    single = values.ndim == 2
    stack = values[None] if single else values
    channels, rows, cols = stack.shape
    if max(rows, cols) > _MAX_SIDE:
        raise ValueError(f"fill_holes takes at most {_MAX_SIDE} cells a side, got {rows} x {cols}")
    cells = rows * cols
    max_cells = min(max_cells, max(rows, cols))
    valid = np.ascontiguousarray(valid, bool).copy()
    valid8 = valid.view(np.uint8)
    # Only valid cells are ever read; invalid ones start at 0, so that those left unfilled are 0.
    flat = np.zeros((channels, cells), np.float32)
    for c in range(channels):
        cv2.copyTo(np.ascontiguousarray(stack[c], np.float32), valid8, flat[c].reshape(rows, cols))
    coords = (np.broadcast_to(np.arange(cols, dtype=np.int16), (rows, cols)).copy(),
              np.broadcast_to(np.arange(rows, dtype=np.int16)[:, None], (rows, cols)).copy())
    for _ in range(passes if max_cells >= 1 else 0):
        if valid.all() or not valid.any():
            break
        reaches, paired = [], []
        for axis, coord in ((1, coords[0]), (0, coords[1])):
            before, after = _reach(valid8, coord, max_cells, axis)
            reaches.append((before.ravel(), after.ravel(), 1 if axis == 1 else cols))
            paired.append(np.maximum(before, after) <= max_cells)
        # Holes by the pairs they have: a row pair only, a column pair only, or both. Each class
        # is interpolated on its own axes, so no work goes to an axis without a pair.
        empty = ~valid
        both = paired[0] & paired[1] & empty
        row_only = (paired[0] & empty) ^ both
        col_only = (paired[1] & empty) ^ both
        classes = [np.flatnonzero(m) for m in (row_only, col_only, both)]
        if not any(h.size for h in classes):
            break
        row_vals, _ = _interpolate(flat, classes[0], *reaches[0])
        col_vals, _ = _interpolate(flat, classes[1], *reaches[1])
        v_row, span_row = _interpolate(flat, classes[2], *reaches[0])
        v_col, span_col = _interpolate(flat, classes[2], *reaches[1])
        # Weights 1 / span: (v_r / s_r + v_c / s_c) / (1 / s_r + 1 / s_c) = (v_r s_c + v_c s_r) / (s_r + s_c).
        v_row *= span_col
        v_col *= span_row
        v_row += v_col
        span_row += span_col
        v_row /= span_row
        # Every read above is done: writing in place keeps "pass k sees pass k-1" exact.
        for holes, values_c in zip(classes, (row_vals, col_vals, v_row)):
            for c in range(channels):
                flat[c][holes] = values_c[c]  # fancy assignment: about twice as fast as np.put
            valid.ravel()[holes] = True
    out = flat.reshape(stack.shape)
    return (out[0] if single else out), valid


def smooth_masked(values: np.ndarray, valid: np.ndarray, *, invalid_is_zero: bool = False) -> np.ndarray:
    """3 x 3 uniform mean over valid neighbours only, at valid cells; NaN elsewhere.

    Args:
        values: ``(H, W)`` or ``(C, H, W)`` (channels sharing the mask); values under an invalid
            mask may be anything, NaN included, and are never used.
        valid: ``(H, W)`` bool.
        invalid_is_zero: every invalid cell of ``values`` holds 0 (as :func:`fill_holes` leaves
            them), so the masking copy is skipped.

    Returns float32 of the shape of ``values``.
    """
    w = valid.astype(np.float32)
    mask = ops.mask8(valid)
    # 1 / (valid neighbours) at valid cells, 0 / 0 = NaN at invalid ones: shared by every channel.
    # The count summed over the bytes (integer sums, the same float32 counts as summing w).
    # In place here and below: a fresh grid-sized result per step costs more than its arithmetic.
    neighbours = cv2.boxFilter(mask, cv2.CV_32F, (3, 3), normalize=False, borderType=cv2.BORDER_CONSTANT)
    per_cell = cv2.divide(w, cv2.multiply(neighbours, w, dst=neighbours), dst=neighbours)
    stack = np.asarray(values, np.float32).reshape(-1, *valid.shape)
    out = np.empty(stack.shape, np.float32)
    for src, dst in zip(stack, out):
        src = np.ascontiguousarray(src)
        if not invalid_is_zero:  # valid cells onto zeros, so NaN under the mask never enters a sum
            src = cv2.copyTo(src, mask, np.zeros(valid.shape, np.float32))
        cv2.boxFilter(src, -1, (3, 3), dst=dst, normalize=False, borderType=cv2.BORDER_CONSTANT)
        cv2.multiply(dst, per_cell, dst=dst)
    return out.reshape(np.shape(values))


_SQUARES = {1: _KERNEL_3X3, 2: np.ones((5, 5), np.uint8)}


def fully_supported(valid: np.ndarray, radius_cells: int = 1) -> np.ndarray:
    """Valid cells whose whole ``2 r + 1`` square neighbourhood is valid (bool ``(H, W)``; cells
    within ``r`` of the border never are). Radius 2 is radius 1 applied twice, in one erosion."""
    square = _SQUARES.get(radius_cells)
    if square is None:
        square = np.ones((2 * radius_cells + 1,) * 2, np.uint8)
    ok = cv2.erode(valid.view(np.uint8), square, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    return ok.view(bool)


def sobel(values: np.ndarray, resolution_m: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`gradient`'s ``(d/dx, d/dy)`` alone, float32 ``(H, W)`` each, per metre of ground."""
    v = np.asarray(values, dtype=np.float32)
    scale = 1.0 / (SOBEL_DIVISOR * resolution_m)
    gx = cv2.Sobel(v, cv2.CV_32F, 1, 0, ksize=3, scale=scale)
    gy = cv2.Sobel(v, cv2.CV_32F, 0, 1, ksize=3, scale=scale)
    return gx, gy


def gradient(values: np.ndarray, valid: np.ndarray, resolution_m: float):
    """Sobel gradient of ``values`` (eqs. 2-3), per metre of ground.

    Returns ``(d/dx, d/dy, valid)``: float32 ``(H, W)`` each, d/dy positive towards +y (increasing
    row); a cell is valid only if all nine inputs are, so the window border never is. Values
    under an invalid mask only reach invalid outputs (NaN may spread there); the mask decides.
    """
    return (*sobel(values, resolution_m), fully_supported(valid))


def gradient_norm(gx: np.ndarray, gy: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """``|grad| = sqrt(gx^2 + gy^2)`` (:func:`ops.hypot`) on ``valid`` cells, NaN elsewhere.

    ``gx``, ``gy``: contiguous float32 ``(H, W)`` (per metre of ground); ``valid``: bool ``(H, W)``.
    Returns float32 ``(H, W)``, a new array.
    """
    return ops.select(valid, ops.hypot(gx, gy), np.full(np.shape(gx), np.nan, np.float32))


def slope_and_direction(gx: np.ndarray, gy: np.ndarray, *, norm2: np.ndarray | None = None):
    """Slope ``atan(|grad h|)`` and ascent azimuth ``atan2(dh/dy, dh/dx)`` in [-pi, pi], rad.

    Float32 of the inputs' shape (contiguous, at most 2-D); NaN where either component is.
    ``norm2``, when the caller has it, is ``ops.norm2(gx, gy)`` and saves computing it again.
    """
    x, y = ops.mat(gx), ops.mat(gy)
    slope = np.arctan(cv2.sqrt(ops.norm2(x, y) if norm2 is None else ops.mat(norm2)))
    # NaN cells throw numpy's arctan2 off its fast path (several times slower on a map with
    # unknown cells): it runs on zeros there, and the NaN comes back from the slope.
    direction = np.arctan2(cv2.patchNaNs(y.copy(), 0.0), cv2.patchNaNs(x.copy(), 0.0))
    cv2.add(direction, cv2.subtract(slope, slope), dst=direction)  # + 0, or NaN with the slope
    return slope.reshape(np.shape(gx)), direction.reshape(np.shape(gx))


def slope_of_gradient(gx: np.ndarray, gy: np.ndarray, variance: np.ndarray):
    """A fused gradient's slope and ascent azimuth (:func:`slope_and_direction`) and the azimuth's
    variance by the delta method, ``variance / |grad|^2`` (inf where the gradient is exactly zero).

    Float32 of the inputs' shape (contiguous, at most 2-D). Returns ``(slope_rad, dir_rad,
    dir_var)``, new arrays.
    """
    norm2 = ops.norm2(gx, gy)
    slope_rad, dir_rad = slope_and_direction(gx, gy, norm2=norm2)
    return slope_rad, dir_rad, cv2.divide(ops.mat(variance), ops.mat(norm2)).reshape(np.shape(gx))
