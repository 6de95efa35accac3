"""The obstacle layer (an extension of the paper, ``core.obstacles``): the cells things standing
on the ground fell in, kept in the fused state until a scan sees ground there and no obstacle near.

It runs before step 1's hole fill, which the obstacle cells may bar
(:attr:`~slopemap.core.params.ObstacleParams.ground_beneath_unknown`).
"""

from __future__ import annotations

import cv2
import numpy as np

from slopemap.core import stages
from slopemap.core.params import CoreParams
from slopemap.core.state import FusedState


def update_obstacles(state: FusedState, obstacle_xyz: np.ndarray | None, binned: stages.Binned, ix0: int,
                     iy0: int, p: CoreParams) -> tuple[FusedState, np.ndarray, np.ndarray]:
    """Obstacles (extension): cells an obstacle point fell in, and unseen gaps between them, kept
    until a scan sees ground there and no obstacle near; returns the state and bool ``(H, W)``
    obstacle and known masks."""
    n = p.grid.cells
    prev = state.arrays.get("obstacle")
    prev_known = state.arrays.get("obstacle_known")
    if prev is None:
        prev = prev_known = np.zeros((n, n), bool)
    seen = np.zeros((n, n), bool)
    if obstacle_xyz is not None and len(obstacle_xyz):
        seen = stages.bin_points(np.asarray(obstacle_xyz), None, origin_ix=ix0, origin_iy=iy0, shape=(n, n),
                                 resolution_m=p.grid.resolution_m).valid
    ground = binned.valid
    # Cleared by ground only with no obstacle point in the cell or next to it: a trunk thinner
    # than two cells, seen from one side, drops its points in a neighbour of the cell it stands in.
    near_seen = cv2.dilate(seen.view(np.uint8), np.ones((3, 3), np.uint8)).view(bool)
    obstacle = (prev | seen) & ~(ground & ~near_seen)
    gap_cells = p.obstacles.gap_kernel_cells(p.grid.resolution_m)
    if gap_cells > 1:
        # An object's outline seen in pieces (a roof hit by a few rings): the cells between the
        # pieces that nothing has ever been seen in are the object too, not ground for the fill.
        # Nothing beyond the window: OpenCV's default border would keep the erosion off the edge
        # and grow obstacles along it, which the moving window then drags into trails.
        closed = cv2.morphologyEx(obstacle.astype(np.uint8), cv2.MORPH_CLOSE,
                                  np.ones((gap_cells, gap_cells), np.uint8), borderType=cv2.BORDER_CONSTANT,
                                  borderValue=0).astype(bool)
        obstacle |= closed & ~(prev_known | ground)
    known = prev_known | seen | ground | obstacle
    return state.replaced(obstacle=obstacle, obstacle_known=known), obstacle, known
