"""Per-cloud stages: binning, line hole filling, masked smoothing, Sobel gradient.

All grids are ``(H, W)`` float32 (value) with a separate ``(H, W)`` bool mask (valid); values
under an invalid mask are unspecified and never read. Row = y, row 0 at the smallest y.
"""

from __future__ import annotations

import dataclasses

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
    """

    height: np.ndarray
    roughness: np.ndarray | None
    valid: np.ndarray
    count: np.ndarray
    points_nonfinite: int
    points_outside: int
    channels: np.ndarray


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
    drop = ~keep
    np.copyto(fx, 0, where=drop)
    np.copyto(fy, rows, where=drop)
    flat = fy.astype(np.intp) * cols + fx.astype(np.intp)  # truncation is floor: kept coords >= 0
    n_kept = int(np.count_nonzero(keep))
    n_nonfinite = 0
    if n_kept < n:
        finite_xy = np.isfinite(xyz[:, 0]) & np.isfinite(xyz[:, 1])
        n_nonfinite = n - int(np.count_nonzero(finite_xy & finite_values))
    count = np.bincount(flat, minlength=cells + cols)[:cells]
    valid = count >= min_points

    weights = [z] if roughness is None else [z, np.asarray(roughness)]
    channels = np.full((len(weights), cells), np.nan, np.float32)
    for out, w in zip(channels, weights):
        np.divide(np.bincount(flat, weights=w, minlength=cells + cols)[:cells], count, out=out, where=valid)
    channels = channels.reshape(len(weights), rows, cols)
    height = channels[0]
    rough = None if roughness is None else channels[1]
    n_outside = n - n_kept - n_nonfinite
    return Binned(height, rough, valid.reshape(shape), count.reshape(shape), n_nonfinite, n_outside, channels)


_FAR = 1e9  # "no valid cell in reach" marker for the nearest-index images


def _nearest_valid(valid_index_low: np.ndarray, valid_index_high: np.ndarray, max_cells: int, axis: int):
    """Flat index of the nearest valid cell at or before / at or after each cell along ``axis``.

    The flat index ``r * W + c`` grows along both rows and columns, so a one-sided max (min)
    filter of the valid cells' flat indices over ``[j - max, j]`` (``[j, j + max]``) finds the
    nearest valid cell in reach.

    Args:
        valid_index_low, valid_index_high: ``(H, W)`` flat index at valid cells, -1e9 / +1e9
            elsewhere.

    Returns:
        ``(before, after)``, ``(H, W)`` each: -1e9 (+1e9) where no valid cell is in reach.
    """
    reach = max_cells + 1
    if axis == 1:
        kernel, anchor_before = np.ones((1, reach), np.uint8), (reach - 1, 0)
    else:
        kernel, anchor_before = np.ones((reach, 1), np.uint8), (0, reach - 1)
    before = cv2.dilate(valid_index_low, kernel, anchor=anchor_before, borderType=cv2.BORDER_CONSTANT,
                        borderValue=-_FAR)
    after = cv2.erode(valid_index_high, kernel, anchor=(0, 0), borderType=cv2.BORDER_CONSTANT, borderValue=_FAR)
    return before, after


def fill_holes(values: np.ndarray, valid: np.ndarray, *, max_cells: int, passes: int = 2):
    """The paper's line hole fill, in float, vectorised.

    For an empty cell, the nearest filled cells left and right in its row within ``max_cells``
    give a linear interpolation by distance; likewise up and down in its column. With both pairs,
    the two values are averaged, each weighted by the inverse of its pair's span. Pass k sees the
    fills of pass k-1.

    Args:
        values: ``(H, W)`` or ``(C, H, W)`` float32; channels share the mask and are filled alike.
            Values under an invalid mask are never read.
        valid: ``(H, W)`` bool.
        max_cells: furthest a filled neighbour may be, in cells.
        passes: number of passes.

    Returns:
        ``(filled values, same shape as values, float32; new valid mask)``. Cells still invalid
        keep their input values.
    """
    single = values.ndim == 2
    stack = values[None] if single else values
    channels, rows, cols = stack.shape
    cells = rows * cols
    # One zero cell past the end: holes without a pair on an axis read it, with weight 0, so no
    # invalid (possibly NaN) cell is ever read and no masking of the input is needed.
    flat = np.empty((channels, cells + 1), np.float32)
    flat[:, :cells] = stack.reshape(channels, cells)
    flat[:, cells] = 0.0
    valid = valid.copy()
    # float32 holds every flat index exactly up to 2**24 cells; beyond, float64.
    index_dtype = np.float32 if cells < 2**24 else np.float64
    flat_index = np.arange(cells, dtype=index_dtype).reshape(rows, cols)
    far = index_dtype(2 * _FAR)
    sentinel = index_dtype(cells)  # flat[:, cells] (also reachable as index -1) is the zero cell
    for _ in range(passes if max_cells >= 1 else 0):
        if valid.all() or not valid.any():
            break
        invalid = ~valid
        # Arithmetic, not np.where: masks of ring clouds defeat branch prediction.
        low = flat_index - invalid * far
        high = flat_index + invalid * far
        pairs = []
        fillable = np.zeros(valid.shape, bool)
        for axis, stride in ((1, 1), (0, cols)):
            before, after = _nearest_valid(low, high, max_cells, axis)
            fillable |= (before >= 0) & (after < _FAR)
            pairs.append((before.ravel(), after.ravel(), index_dtype(stride)))
        holes = np.flatnonzero(fillable & invalid)
        if holes.size == 0:
            break
        here = holes.astype(index_dtype)
        num = np.zeros((channels, holes.size), np.float32)
        den = np.zeros(holes.size, np.float32)
        for before, after, stride in pairs:
            b = np.take(before, holes)
            a = np.take(after, holes)
            # A missing side is -1e9 / +1e9: the span stays positive and finite, the weight is
            # made 0, and the index is clamped onto the zero sentinel (index -1 and ``cells``).
            span = a - b  # flat-index units: cells * stride
            t = here - b
            t /= span
            weight = ((b >= 0) & (a < _FAR)).astype(np.float32)
            weight *= stride
            weight /= span  # 1 / span in cells, or 0
            np.maximum(b, -1, out=b)
            np.minimum(a, sentinel, out=a)
            i_before = b.astype(np.intp)
            i_after = a.astype(np.intp)
            t = t.astype(np.float32, copy=False)
            for c in range(channels):
                v_b = np.take(flat[c], i_before)
                v = np.take(flat[c], i_after)
                v -= v_b
                v *= t
                v += v_b
                v *= weight
                num[c] += v
            den += weight
        # Every read above is done: writing in place keeps "pass k sees pass k-1" exact.
        flat[:, holes] = num / den
        valid.ravel()[holes] = True
    out = flat[:, :cells].reshape(stack.shape)
    return (out[0] if single else out), valid


def smooth_masked(values: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """3 x 3 uniform mean over valid neighbours only, at valid cells; NaN elsewhere.

    Args:
        values: ``(H, W)`` or ``(C, H, W)`` (channels sharing the mask); values under an invalid
            mask may be anything, NaN included, and are never used.
        valid: ``(H, W)`` bool.

    Returns float32 of the shape of ``values``.
    """
    w = valid.astype(np.float32)
    weight = cv2.boxFilter(w, -1, (3, 3), normalize=False, borderType=cv2.BORDER_CONSTANT)
    cv2.multiply(weight, w, dst=weight)
    mask = ops.mask8(valid)
    stack = np.asarray(values, np.float32).reshape(-1, *valid.shape)
    out = np.empty(stack.shape, np.float32)
    for src, dst in zip(stack, out):
        # Only valid cells are copied onto zeros, so NaN under the mask never enters a sum.
        total = cv2.copyTo(np.ascontiguousarray(src), mask, np.zeros(valid.shape, np.float32))
        cv2.boxFilter(total, -1, (3, 3), dst=total, normalize=False, borderType=cv2.BORDER_CONSTANT)
        cv2.multiply(total, w, dst=total)
        cv2.divide(total, weight, dst=dst)  # 0 / 0 = NaN at invalid cells
    return out.reshape(np.shape(values))


def fully_supported(valid: np.ndarray) -> np.ndarray:
    """Valid cells whose whole 3 x 3 neighbourhood is valid (bool ``(H, W)``; the border never is)."""
    ok = cv2.erode(valid.view(np.uint8), _KERNEL_3X3, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    return ok.view(bool)


def gradient(values: np.ndarray, valid: np.ndarray, resolution_m: float):
    """Sobel gradient of ``values`` (eqs. 2-3), per metre of ground.

    Returns ``(d/dx, d/dy, valid)``: float32 ``(H, W)`` each, d/dy positive towards +y (increasing
    row); a cell is valid only if all nine inputs are, so the window border never is. Values
    under an invalid mask only reach invalid outputs (NaN may spread there); the mask decides.
    """
    v = np.asarray(values, dtype=np.float32)
    scale = 1.0 / (SOBEL_DIVISOR * resolution_m)
    gx = cv2.Sobel(v, cv2.CV_32F, 1, 0, ksize=3, scale=scale)
    gy = cv2.Sobel(v, cv2.CV_32F, 0, 1, ksize=3, scale=scale)
    return gx, gy, fully_supported(valid)


def slope_and_direction(gx: np.ndarray, gy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Slope ``atan(|grad h|)`` and ascent azimuth ``atan2(dh/dy, dh/dx)`` in [-pi, pi], rad.

    Float32 of the inputs' shape (contiguous, at most 2-D); NaN where either component is.
    """
    x, y = ops.mat(gx), ops.mat(gy)
    slope = np.arctan(ops.hypot(x, y))
    # NaN cells throw numpy's arctan2 off its fast path (several times slower on a map with
    # unknown cells): it runs on zeros there, and the NaN comes back from the slope.
    direction = np.arctan2(cv2.patchNaNs(y.copy(), 0.0), cv2.patchNaNs(x.copy(), 0.0))
    cv2.add(direction, cv2.subtract(slope, slope), dst=direction)  # + 0, or NaN with the slope
    return slope.reshape(np.shape(gx)), direction.reshape(np.shape(gx))
