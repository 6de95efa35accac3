"""Lethal-slope cost map: threshold, vegetation filter, opening then closing, cost values.

Pure image kernels over ``(H, W)`` arrays; the cost values follow nav_msgs/OccupancyGrid.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from slopemap.core import layers
from slopemap.core.params import LethalParams


def vegetation_mask(candidate: np.ndarray, grad_x: np.ndarray, grad_y: np.ndarray,
                    roughness_grad_x: np.ndarray, roughness_grad_y: np.ndarray,
                    roughness_grad_valid: np.ndarray, params: LethalParams) -> np.ndarray:
    """Candidates that are false slopes: |grad r| above the minimum and aligned with the ascent.

    Vegetation of increasing height raises the apparent ground and the roughness in the same
    direction, so a steep-looking patch whose roughness climbs with it is vegetation. The angle
    test is on the dot product (cos angle > cos max), so no trigonometry per cell.

    With ``params.vegetation_rule == "residual"`` such a candidate is vegetation only if the slope
    left once the vegetation's own rise is taken out, |grad h - k grad r| with k =
    ``vegetation_height_per_roughness_m``, is no longer lethal: vegetation growing up a real
    lethal slope leaves the slope under it, and that stays lethal (the paper's rule frees it).

    Args:
        candidate: bool ``(H, W)``, lethal candidates (known slope above the threshold).
        grad_x, grad_y: float32 ``(H, W)``, the fused height gradient, m/m.
        roughness_grad_x, roughness_grad_y: float32 ``(H, W)``, grad roughness, 1/m.
        roughness_grad_valid: bool ``(H, W)``.

    Returns bool ``(H, W)``.
    """
    out = np.zeros_like(candidate)
    if not params.vegetation_filter:
        return out
    # Candidates are a small part of a map: test only them.
    cells = np.flatnonzero(candidate & roughness_grad_valid)
    if cells.size == 0:
        return out
    gx, gy = np.take(grad_x, cells), np.take(grad_y, cells)
    rx, ry = np.take(roughness_grad_x, cells), np.take(roughness_grad_y, cells)
    r_sq = rx * rx + ry * ry
    strong = r_sq > np.float32(params.roughness_grad_min_per_m) ** 2
    norm = np.sqrt((gx * gx + gy * gy) * r_sq)
    aligned = gx * rx + gy * ry > np.float32(math.cos(math.radians(params.alignment_max_deg))) * norm
    false_slope = strong & aligned
    if params.vegetation_rule == "residual":
        k = np.float32(params.vegetation_height_per_roughness_m)
        ux, uy = gx - k * rx, gy - k * ry
        false_slope &= ux * ux + uy * uy <= np.float32(math.tan(math.radians(params.lethal_slope_deg))) ** 2
    out.ravel()[cells[false_slope]] = True
    return out


def open_close(mask: np.ndarray, kernel_cells: int, unknown: np.ndarray | None = None) -> np.ndarray:
    """Morphological opening then closing with a square ``kernel_cells`` kernel; bool ``(H, W)``.

    Opening removes specks smaller than the kernel; closing then fills gaps narrower than it.
    Pixels beyond the array edge do not erode or dilate (OpenCV's default border).

    With ``unknown`` (bool ``(H, W)``, cells without a slope), the opening counts unknown cells as
    lethal and keeps only what ``mask`` had: a lethal edge against cells the sensor has not seen
    (the crest of a berm whose far side is hidden) is then not eaten away, as the paper's opening
    eats it, while a speck in the open is still removed. The result never adds a cell to ``mask``
    but through the closing.
    """
    if kernel_cells <= 1:
        return mask
    kernel = np.ones((kernel_cells, kernel_cells), np.uint8)
    # a view, not a copy: the opening writes a new array
    m = (np.ascontiguousarray(mask, bool) if unknown is None else np.bitwise_or(mask, unknown)).view(np.uint8)
    m = cv2.morphologyEx(m, cv2.MORPH_OPEN, kernel)
    if unknown is not None:
        cv2.bitwise_and(m, mask.view(np.uint8), dst=m)
    m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, kernel)
    return m.view(bool)


def mask_layer(mask: np.ndarray, known: np.ndarray) -> np.ndarray:
    """A uint8 0/1 layer from ``mask`` with 255 where not ``known``."""
    # k - 1 wraps to 255 (layers.UNKNOWN_U8) where not known and is 0 where known, then | m: m where
    # known, 255 elsewhere; branch-free, two passes.
    out = np.subtract(known.view(np.uint8), np.uint8(1), dtype=np.uint8)
    out |= mask.view(np.uint8)
    return out


def cost_layer(slope_rad: np.ndarray, known: np.ndarray, lethal: np.ndarray, params: LethalParams,
               vegetation: np.ndarray | None = None) -> np.ndarray:
    """int8 cost: -1 unknown (never free), 100 lethal, else 0, or 1..99 by slope when graded; a
    slope removed as ``vegetation`` costs at least ``params.vegetation_cost`` (never silently free)."""
    if params.graded_cost:
        threshold = math.radians(params.lethal_slope_deg)
        with np.errstate(invalid="ignore"):
            graded = 1 + np.floor((layers.COST_GRADED_MAX - 1) * np.clip(slope_rad / threshold, 0.0, 1.0))
        free = np.nan_to_num(graded, nan=layers.COST_FREE).astype(np.int16)
    else:
        free = np.int16(layers.COST_FREE)
    if vegetation is not None and params.vegetation_cost > 0:
        free = np.maximum(free, vegetation.view(np.uint8).astype(np.int16) * np.int16(params.vegetation_cost))
    # Branch-free: value = lethal ? 100 : free; cost = known ? value : -1.
    value = free + lethal.view(np.uint8) * (np.int16(layers.COST_LETHAL) - free)
    cost = known.view(np.uint8) * (value - np.int16(layers.UNKNOWN_COST)) + np.int16(layers.UNKNOWN_COST)
    return cost.astype(np.int8)
