"""Per-cloud stages: binning, line hole filling, masked smoothing, Sobel gradient.

All grids are ``(H, W)`` float32 (value) with a separate ``(H, W)`` bool mask (valid); values
under an invalid mask are unspecified and never read. Row = y, row 0 at the smallest y.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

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
    """

    height: np.ndarray
    roughness: np.ndarray | None
    valid: np.ndarray
    count: np.ndarray
    points_nonfinite: int
    points_outside: int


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
    inv_r = 1.0 / resolution_m
    # Fractional cell coordinates relative to the window; NaN fails every comparison, so
    # non-finite x or y drop out here with no separate pass.
    fx = xyz[:, 0] * inv_r - origin_ix
    fy = xyz[:, 1] * inv_r - origin_iy
    keep = (fx >= 0) & (fx < cols) & (fy >= 0) & (fy < rows)
    z = xyz[keep, 2]
    rough_in = None if roughness is None else np.asarray(roughness)[keep]
    finite = np.isfinite(z) if rough_in is None else np.isfinite(z) & np.isfinite(rough_in)
    n_kept = int(np.count_nonzero(keep))
    n_bad_value = n_kept - int(np.count_nonzero(finite))
    if n_bad_value:
        keep[np.flatnonzero(keep)[~finite]] = False
        z = z[finite]
        rough_in = None if rough_in is None else rough_in[finite]
    # Truncation is floor here: kept coordinates are >= 0.
    flat = fy[keep].astype(np.intp) * cols + fx[keep].astype(np.intp)
    outside = ~keep
    n_bad_xy = int(np.count_nonzero(~np.isfinite(xyz[outside, :2]).all(axis=1))) if n_kept < n else 0
    cells = rows * cols
    count = np.bincount(flat, minlength=cells)
    valid = count >= min_points
    safe = np.maximum(count, 1)
    height = np.bincount(flat, weights=z, minlength=cells) / safe
    height = np.where(valid, height, np.nan).astype(np.float32).reshape(shape)
    rough = None
    if rough_in is not None:
        rough = np.bincount(flat, weights=rough_in, minlength=cells) / safe
        rough = np.where(valid, rough, np.nan).astype(np.float32).reshape(shape)
    n_nonfinite = n_bad_xy + n_bad_value
    n_outside = n - n_kept - n_bad_xy
    return Binned(height, rough, valid.reshape(shape), count.reshape(shape), n_nonfinite, n_outside)


_FAR = np.float32(1e9)  # "no valid cell in reach" marker for the nearest-index images


def _nearest_valid(valid: np.ndarray, max_cells: int, axis: int) -> tuple[np.ndarray, np.ndarray]:
    """Index along ``axis`` of the nearest valid cell at or before / at or after each cell.

    A one-sided max (min) filter of the positions of valid cells over ``[j - max, j]``
    (``[j, j + max]``): -1e9 (1e9) where no valid cell is in reach. float32 ``(H, W)`` each.
    """
    rows, cols = valid.shape
    reach = max_cells + 1
    if axis == 1:
        pos = np.arange(cols, dtype=np.float32)[None, :]
        kernel, anchor_before = np.ones((1, reach), np.uint8), (reach - 1, 0)
    else:
        pos = np.arange(rows, dtype=np.float32)[:, None]
        kernel, anchor_before = np.ones((reach, 1), np.uint8), (0, reach - 1)
    before = cv2.dilate(np.where(valid, pos, -_FAR), kernel, anchor=anchor_before,
                        borderType=cv2.BORDER_CONSTANT, borderValue=float(-_FAR))
    after = cv2.erode(np.where(valid, pos, _FAR), kernel, anchor=(0, 0),
                      borderType=cv2.BORDER_CONSTANT, borderValue=float(_FAR))
    return before, after


def fill_holes(values: np.ndarray, valid: np.ndarray, *, max_cells: int, passes: int = 2):
    """The paper's line hole fill, in float, vectorised.

    For an empty cell, the nearest filled cells left and right in its row within ``max_cells``
    give a linear interpolation by distance; likewise up and down in its column. With both pairs,
    the two values are averaged, each weighted by the inverse of its pair's span. Pass k sees the
    fills of pass k-1.

    Args:
        values: ``(H, W)`` or ``(C, H, W)`` float32; channels share the mask and are filled alike.
        valid: ``(H, W)`` bool.
        max_cells: furthest a filled neighbour may be, in cells.
        passes: number of passes.

    Returns:
        ``(filled values, same shape as values, float32; new valid mask)``.
    """
    single = values.ndim == 2
    stack = values[None] if single else values
    channels, rows, cols = stack.shape
    flat = np.where(valid, stack, 0.0).astype(np.float32).reshape(channels, -1)
    valid = valid.copy()
    for _ in range(passes if max_cells >= 1 else 0):
        if valid.all() or not valid.any():
            break
        axes = []
        fillable = np.zeros(valid.shape, bool)
        for axis, stride in ((1, 1), (0, cols)):
            before, after = _nearest_valid(valid, max_cells, axis)
            ok = (before >= 0) & (after < _FAR)
            fillable |= ok
            axes.append((before.ravel(), after.ravel(), ok.ravel(), axis, stride))
        holes = np.flatnonzero(fillable & ~valid)
        if holes.size == 0:
            break
        num = np.zeros((channels, holes.size), np.float32)
        den = np.zeros(holes.size, np.float32)
        for before, after, ok, axis, stride in axes:
            ok_h = np.take(ok, holes)
            here = (holes % cols if axis == 1 else holes // cols).astype(np.float32)
            # Holes without a pair on this axis get a dummy span of 1 and weight 0.
            b = np.where(ok_h, np.take(before, holes), here)
            a = np.where(ok_h, np.take(after, holes), here)
            span = np.maximum(a - b, 1.0)
            weight = np.where(ok_h, 1.0 / span, 0.0).astype(np.float32)
            t = (here - b) / span
            line_start = holes - here.astype(np.intp) * stride
            i_before = line_start + b.astype(np.intp) * stride
            i_after = line_start + a.astype(np.intp) * stride
            for c in range(channels):
                v_b = np.take(flat[c], i_before)
                num[c] += (v_b + t * (np.take(flat[c], i_after) - v_b)) * weight
            den += weight
        # Every read above is done: writing in place keeps "pass k sees pass k-1" exact.
        flat[:, holes] = num / den
        valid.ravel()[holes] = True
    out = flat.reshape(stack.shape)
    return (out[0] if single else out), valid


def smooth_masked(values: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """3 x 3 uniform mean over valid neighbours only, at valid cells; float32 ``(H, W)``, NaN elsewhere."""
    v = np.where(valid, values, 0.0).astype(np.float32)
    w = valid.astype(np.float32)
    total = cv2.boxFilter(v, -1, (3, 3), normalize=False, borderType=cv2.BORDER_CONSTANT)
    weight = cv2.boxFilter(w, -1, (3, 3), normalize=False, borderType=cv2.BORDER_CONSTANT)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(valid, total / weight, np.nan).astype(np.float32)


def fully_supported(valid: np.ndarray) -> np.ndarray:
    """Valid cells whose whole 3 x 3 neighbourhood is valid (bool ``(H, W)``; the border never is)."""
    ok = cv2.erode(valid.view(np.uint8), _KERNEL_3X3, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    return ok.view(bool)


def gradient(values: np.ndarray, valid: np.ndarray, resolution_m: float):
    """Sobel gradient of ``values`` (eqs. 2-3), per metre of ground.

    Returns ``(d/dx, d/dy, valid)``: float32 ``(H, W)`` each, d/dy positive towards +y (increasing
    row); a cell is valid only if all nine inputs are, so the window border never is.
    """
    v = np.where(valid, values, 0.0).astype(np.float32)
    scale = 1.0 / (SOBEL_DIVISOR * resolution_m)
    gx = cv2.Sobel(v, cv2.CV_32F, 1, 0, ksize=3, scale=scale)
    gy = cv2.Sobel(v, cv2.CV_32F, 0, 1, ksize=3, scale=scale)
    return gx, gy, fully_supported(valid)


def slope_and_direction(gx: np.ndarray, gy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Slope ``atan(|grad h|)`` and ascent azimuth ``atan2(dh/dy, dh/dx)``, rad, float32."""
    return np.arctan(np.hypot(gx, gy)), np.arctan2(gy, gx)
