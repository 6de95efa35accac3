"""Isotropic shortest-time paths on a costmap, with scikit-image's geometric minimum-cost path.

The map says per cell: unknown (-1), free (0), graded (1..99) or lethal (100), the
nav_msgs/OccupancyGrid values of the ``cost`` layer, and optionally how fast the vehicle may go
there (``speed_limit``). :func:`cell_times` turns that into seconds per metre, with lethal cells
grown by the vehicle's footprint and made impassable (inf) and unknown cells passable at a
penalty; :func:`shortest_path` runs ``skimage.graph.MCP_Geometric`` (Dijkstra over the
8-neighbourhood, diagonal steps weighted by their length) from the start to the goal.

The service's ``lethal`` layer has already had an opening and a closing of the vehicle's size: that
removes specks and fills gaps, it does not keep the vehicle's edge off a slope. The footprint is
therefore added here, by dilating the known-lethal cells with a disc of the footprint's radius.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
from skimage.graph import MCP_Geometric

from slopemap.core import layers

#: OccupancyGrid values (the service's ``cost`` layer).
UNKNOWN, LETHAL = layers.UNKNOWN_COST, layers.COST_LETHAL


@dataclasses.dataclass(frozen=True)
class GridCosts:
    """How a costmap prices a metre.

    Attributes:
        nominal_speed_mps: speed on free ground when the map gives no speed limit, m/s (> 0).
        unknown_penalty: unknown cells cost ``1 + unknown_penalty`` times free ones (>= 0): the
            vehicle may plan into what it has not seen, to see it, but prefers what it has. Kept
            small, since behind any rise lies a long shadow: a large penalty sends the vehicle round
            every hillock it cannot see past.
        graded_weight: a graded cell of cost c costs ``1 + graded_weight * c / 99`` times a free one.
        footprint_radius_m: known-lethal cells are grown by this radius, m (>= 0): half the vehicle's
            width plus a margin, so its edge stays off what the centre avoids.
        use_slope_cost: False prices every known cell as free ground (the paper's Test 6 run with
            slopes ignored); unknown cells keep their penalty.
    """

    nominal_speed_mps: float = 3.0
    unknown_penalty: float = 0.25
    graded_weight: float = 2.0
    footprint_radius_m: float = 1.0
    use_slope_cost: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.nominal_speed_mps) and self.nominal_speed_mps > 0):
            raise ValueError(f"nominal_speed_mps must be > 0, got {self.nominal_speed_mps!r}")
        for name in ("unknown_penalty", "graded_weight", "footprint_radius_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be >= 0, got {value!r}")


def disc(radius_cells: float) -> np.ndarray:
    """uint8 ``(2k+1, 2k+1)`` disc of the cells whose centres lie within ``radius_cells``, k = floor."""
    k = int(math.floor(radius_cells))
    yy, xx = np.mgrid[-k:k + 1, -k:k + 1]
    return (xx * xx + yy * yy <= radius_cells * radius_cells + 1e-9).astype(np.uint8)


def inflate(mask: np.ndarray, radius_m: float, resolution_m: float) -> np.ndarray:
    """bool ``(H, W)``: ``mask`` grown by ``radius_m`` (cells whose centre is within it of a set cell)."""
    mask = np.asarray(mask, bool)
    radius_cells = radius_m / resolution_m
    if radius_cells < 1.0 or not mask.any():
        return mask.copy()
    return cv2.dilate(mask.view(np.uint8), disc(radius_cells)).astype(bool)


def cell_times(cost: np.ndarray, resolution_m: float, params: GridCosts,
               speed_mps: np.ndarray | None = None) -> np.ndarray:
    """Seconds per metre through each cell; inf where the vehicle must not be.

    Args:
        cost: ``(H, W)`` int8, the OccupancyGrid values (-1 unknown, 0..100).
        resolution_m: cell side, m.
        params: the pricing.
        speed_mps: ``(H, W)`` float, the map's speed limit, m/s (NaN unknown; <= 0 not at all), or None
            for ``params.nominal_speed_mps`` everywhere. Ignored when ``params.use_slope_cost`` is False.

    Returns:
        ``(H, W)`` float64.
    """
    cost = np.asarray(cost, np.int16)
    known = cost != UNKNOWN
    free_s = 1.0 / params.nominal_speed_mps
    if not params.use_slope_cost:
        return np.where(known, free_s, free_s * (1.0 + params.unknown_penalty))
    per_m = np.full(cost.shape, free_s)
    if speed_mps is not None:
        speed = np.asarray(speed_mps, np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            per_m = np.where(np.isfinite(speed), np.where(speed > 0, 1.0 / speed, np.inf), free_s)
    graded = known & (cost > 0) & (cost < LETHAL)
    per_m = np.where(graded, per_m * (1.0 + params.graded_weight * cost / 99.0), per_m)
    per_m = np.where(known, per_m, free_s * (1.0 + params.unknown_penalty))
    blocked = inflate(known & (cost >= LETHAL), params.footprint_radius_m, resolution_m)
    return np.where(blocked, np.inf, per_m)


def free_start(times: np.ndarray, start_rc: tuple[int, int], cost: np.ndarray) -> np.ndarray:
    """``times`` with the start cell passable when only the footprint's growth covers it: a vehicle
    that finds itself near a slope may still drive away from it (never through a lethal cell)."""
    r, c = start_rc
    if math.isfinite(times[r, c]) or int(cost[r, c]) >= LETHAL:
        return times
    out = times.copy()
    finite = times[np.isfinite(times)]
    out[r, c] = float(finite.max()) if finite.size else 1.0
    return out


def shortest_path(times: np.ndarray, start_rc: tuple[int, int], goal_rc: tuple[int, int],
                  resolution_m: float) -> tuple[list[tuple[int, int]], float] | None:
    """The least-time 8-connected path of cells from start to goal and its time, s; None if none.

    ``times`` is seconds per metre per cell (:func:`cell_times`); a step costs its length times the
    mean of its two cells' times, the geometric rule of ``MCP_Geometric``.
    """
    rows, cols = times.shape
    for name, (r, c) in (("start", start_rc), ("goal", goal_rc)):
        if not (0 <= r < rows and 0 <= c < cols):
            raise ValueError(f"{name} cell {(r, c)} is outside the {rows}x{cols} map")
    if not (math.isfinite(times[start_rc]) and math.isfinite(times[goal_rc])):
        return None
    mcp = MCP_Geometric(times, fully_connected=True, sampling=(resolution_m, resolution_m))
    cumulative, _ = mcp.find_costs([start_rc], [goal_rc], find_all_ends=False)
    total = float(cumulative[goal_rc])
    if not math.isfinite(total):
        return None
    return [tuple(map(int, rc)) for rc in mcp.traceback(goal_rc)], total
