"""From the map's heading layers to the heading planner's inputs: footprint, unknown cells, and a
coarser grid so that a replan fits in the time between two.

The heading planner (:mod:`slopemap_lab.plan.headings`) relaxes ``N x H x W`` states per sweep and
needs about ``H + W`` sweeps, so its time grows as the cube of the window's side: a 167 x 167
window at 0.3 m takes most of a second here, the same window at 0.6 m an eighth of it. A planner
cell of ``factor x factor`` map cells blocks a heading when any of its known cells does (the
coarse map is never more permissive than the fine one), and goes as fast as its slowest known cell.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np

from slopemap_lab.plan.grid import disc
from slopemap_lab.plan.headings import allowed_from_bits


@dataclasses.dataclass(frozen=True)
class HeadingInputs:
    """What :func:`slopemap_lab.plan.headings.step_costs` takes, on the planner's grid.

    Attributes:
        allowed: ``(N, h, w)`` bool, heading bin k allowed at the cell.
        speed_mps: ``(h, w)`` float64, m/s.
        known: ``(h, w)`` bool, the map has seen some of the cell.
        resolution_m: the planner grid's cell side, m.
        factor: map cells per planner cell along each axis.
    """

    allowed: np.ndarray
    speed_mps: np.ndarray
    known: np.ndarray
    resolution_m: float
    factor: int


def _pool(a: np.ndarray, factor: int, fill: float, reduce: str) -> np.ndarray:
    """Block-reduce ``(H, W)`` by ``factor`` (``"max"`` or ``"min"``), edge blocks padded with ``fill``."""
    rows, cols = a.shape
    h, w = -(-rows // factor), -(-cols // factor)
    padded = np.full((h * factor, w * factor), fill, dtype=a.dtype)
    padded[:rows, :cols] = a
    blocks = padded.reshape(h, factor, w, factor)
    return blocks.max(axis=(1, 3)) if reduce == "max" else blocks.min(axis=(1, 3))


def heading_inputs(blocked_bits: np.ndarray, speed_mps: np.ndarray, heading_bins: int, resolution_m: float, *,
                   factor: int = 1, footprint_radius_m: float = 1.0,
                   unknown_speed_mps: float = 1.5) -> HeadingInputs:
    """The heading planner's inputs from the ``headings_blocked`` and ``speed_limit`` layers.

    Args:
        blocked_bits: ``(H, W)`` uint16, bit k set = heading 2 pi k / N blocked; 0xFFFF unknown.
        speed_mps: ``(H, W)`` float32, the speed limit, m/s; NaN unknown.
        heading_bins: N.
        resolution_m: the map's cell side, m.
        factor: map cells per planner cell (>= 1).
        footprint_radius_m: a heading blocked at a known cell is blocked wherever the vehicle's
            footprint, a disc of this radius, would overlap that cell, m.
        unknown_speed_mps: the speed planned through unknown cells, m/s (> 0): the penalty that
            makes the vehicle prefer what it has seen, without forbidding what it has not.
    """
    if not (isinstance(factor, int) and factor >= 1):
        raise ValueError(f"factor must be an integer >= 1, got {factor!r}")
    if not (math.isfinite(unknown_speed_mps) and unknown_speed_mps > 0):
        raise ValueError(f"unknown_speed_mps must be > 0, got {unknown_speed_mps!r}")
    bits = np.asarray(blocked_bits, np.uint16)
    speed = np.asarray(speed_mps, np.float64)
    known = np.isfinite(speed) & (bits != 0xFFFF)
    # (N, H, W), known cells only; a cell the vehicle may not enter at all (speed 0: lethal) blocks all
    blocked = ~allowed_from_bits(bits, heading_bins, known) | ((speed <= 0) & known)[None]
    fine_speed = np.where(known, speed, np.inf)
    coarse_known = _pool(known.astype(np.uint8), factor, 0, "max").astype(bool)
    coarse_speed = _pool(fine_speed, factor, np.inf, "min")
    coarse_speed = np.where(coarse_known, coarse_speed, unknown_speed_mps)
    r = resolution_m * factor
    kernel = disc(footprint_radius_m / r) if footprint_radius_m / r >= 1.0 else None
    allowed = np.empty((heading_bins, *coarse_known.shape), bool)
    for b in range(heading_bins):  # N small images: one pool and one dilation each
        coarse = _pool(blocked[b].view(np.uint8), factor, 0, "max")
        if kernel is not None and coarse.any():
            coarse = cv2.dilate(coarse, kernel)
        allowed[b] = coarse == 0
    return HeadingInputs(allowed, coarse_speed, coarse_known, r, factor)
