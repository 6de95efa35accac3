"""Step 1, one cloud's instantaneous map: its heights binned (eq. 1), holes filled along rows
and columns (obstacle cells may bar the fill), smoothed, and the Sobel gradient (eqs. 2-3).

Nothing here reads the fused state: the map of one cloud alone, which steps 2 and 3
(:mod:`slopemap.core.fuse`) fold into the state.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from slopemap.core import stages
from slopemap.core.kernels import Kernels
from slopemap.core.params import CoreParams


@dataclasses.dataclass(frozen=True)
class Instant:
    """Step 1, one cloud's instantaneous map; ``(H, W)`` arrays unless stated.

    Attributes:
        binned: the per-cell means before filling.
        valid: bool, cells observed or filled.
        smoothed: ``(C, H, W)`` float32, height (m) then roughness if the cloud has it.
        grad_x, grad_y: float32 Sobel dh/dx, dh/dy, m/m.
        grad_ok: bool, cells whose gradient is valid.
    """

    binned: stages.Binned
    valid: np.ndarray
    smoothed: np.ndarray
    grad_x: np.ndarray
    grad_y: np.ndarray
    grad_ok: np.ndarray

    @property
    def height_m(self) -> np.ndarray:
        return self.smoothed[0]

    @property
    def roughness(self) -> np.ndarray | None:
        """Float32 smoothed roughness, or None when the cloud has none."""
        return None if self.binned.roughness is None else self.smoothed[1]


def bin_cloud(xyz_map: np.ndarray, roughness: np.ndarray | None, origin_ix: int, origin_iy: int,
              p: CoreParams, kernels: Kernels) -> stages.Binned:
    """Step 1a: bin the cloud's heights (eq. 1)."""
    n = p.grid.cells
    return kernels.bin_points(xyz_map, roughness, origin_ix=origin_ix, origin_iy=origin_iy, shape=(n, n),
                              resolution_m=p.grid.resolution_m, min_points=p.instant.min_points_per_cell)


def _fill(binned: stages.Binned, barrier: np.ndarray | None, max_cells: int, passes: int,
          kernels: Kernels) -> tuple[np.ndarray, np.ndarray]:
    """The line hole fill of ``binned``; with ``barrier`` (bool ``(H, W)``, obstacle cells), no
    hole is filled from or across a barrier cell, and barrier cells without ground stay holes.

    The barrier rides along as one more channel, 1 on barrier cells and 0 on ground: a hole whose
    fill reads a barrier cell in any pass gets a value above 0 there and is left a hole (also when
    its other axis alone would have filled it). The fill kernels are untouched.
    """
    if barrier is None or not barrier.any():
        return kernels.fill_holes(binned.channels, binned.valid, max_cells=max_cells, passes=passes)
    channels = np.concatenate([binned.channels, barrier.astype(np.float32)[None]])
    filled, valid = kernels.fill_holes(channels, binned.valid | barrier, max_cells=max_cells, passes=passes)
    valid &= binned.valid | (filled[-1] == 0.0)
    filled = filled[:-1]
    filled[:, ~valid] = 0.0  # as the fill leaves its holes
    return filled, valid


def instant_map(binned: stages.Binned, barrier: np.ndarray | None, p: CoreParams, kernels: Kernels) -> Instant:
    """Step 1b: fill holes along rows and columns, smooth, Sobel gradient (eqs. 2-3)."""
    r = p.grid.resolution_m
    max_cells = int(math.floor(p.instant.hole_fill_max_m / r + 1e-9))
    filled, valid = _fill(binned, barrier, max_cells, p.instant.hole_fill_passes, kernels)
    # The fill leaves its unfilled cells at 0.
    smoothed = stages.smooth_masked(filled, valid, invalid_is_zero=True)
    # A gradient reads nine smoothed cells; with full support each of them read nine valid ones.
    grad_ok = stages.fully_supported(valid, 2 if p.instant.gradient_full_support else 1)
    gx, gy = stages.sobel(smoothed[0], r)
    return Instant(binned, valid, smoothed, gx, gy, grad_ok)
