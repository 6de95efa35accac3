"""The demo's planning participant: a Zenoh session of its own that reads the map the way a
navigation stack would, and plans from the vehicle's pose to the goal.

- It subscribes to the CDR costmap (``keys.costmap``, nav_msgs/OccupancyGrid) and keeps the newest.
- With the service's cost (``isotropic``) it also asks ``latest?layers=speed_limit`` and plans the
  least-time path on the 8-neighbourhood (:mod:`slopemap_lab.plan.grid`, scikit-image's geometric
  minimum-cost path): lethal cells grown by the footprint are impassable, unknown cells cost a quarter more than
  free ones. ``slopes_ignored`` prices every known cell as free (the paper's Test 6 run without
  the slope cost).
- Heading-aware (``headings``) it asks ``latest?layers=headings_blocked,speed_limit`` and plans
  over (cell, heading) with a turning cost (:mod:`slopemap_lab.plan.headings`) on a grid twice as
  coarse as the map (:mod:`slopemap_lab.plan.layers`).

When no path exists it says so (``status = "no_path"``) and the vehicle stands: the caller plans
again on the next map, which may have seen a way, and gives up after a while. A goal outside the
map window is planned to the window's cell nearest it.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from typing import Any

import numpy as np
import zenoh

from slopemap.client import ClientError, Costmap
from slopemap.client.query import latest
from slopemap.core.layers import HEADINGS_BLOCKED, SPEED_LIMIT
from slopemap_lab.plan import cost_to_go, plan, step_costs
from slopemap_lab.plan.grid import LETHAL, GridCosts, cell_times, free_start, shortest_path
from slopemap_lab.plan.layers import heading_inputs
from slopemap.service.session import endpoints_config

#: The planner's modes.
SLOPES_IGNORED, ISOTROPIC, HEADINGS = "slopes_ignored", "isotropic", "headings"
MODES = (SLOPES_IGNORED, ISOTROPIC, HEADINGS)


@dataclasses.dataclass(frozen=True)
class PlannerOptions:
    """How the planner plans.

    Attributes:
        mode: one of :data:`MODES`.
        costs: the isotropic pricing (footprint, unknown penalty, top speed).
        turn_s: heading-aware: time of a turn in place by one heading bin, s.
        coarsen: heading-aware: map cells per planner cell along each axis.
        unknown_speed_mps: heading-aware: the speed planned through unknown cells, m/s.
    """

    mode: str
    costs: GridCosts = GridCosts()
    turn_s: float = 0.3
    coarsen: int = 2
    unknown_speed_mps: float = 2.4

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {', '.join(MODES)}, got {self.mode!r}")


@dataclasses.dataclass(frozen=True)
class PlanResult:
    """One replan: ``status`` ``ok`` | ``no_path`` | ``no_map``; the path ``(M, 2)`` m from the vehicle
    to the goal and the speed cap at each waypoint, m/s (NaN: none known); the planned time, s; the
    wall time the planning took, s; and the stamp of the map planned on, ns."""

    status: str
    reason: str = ""
    path_xy: np.ndarray = dataclasses.field(default_factory=lambda: np.empty((0, 2)))
    speed_caps_mps: np.ndarray = dataclasses.field(default_factory=lambda: np.empty(0))
    cost_s: float = math.nan
    planning_s: float = 0.0
    map_stamp_ns: int = 0


def _window_cell(x: float, y: float, origin: tuple[float, float], r: float, shape: tuple[int, int]) -> tuple[int, int]:
    """The cell holding ``(x, y)``, clamped into the window."""
    row = int(math.floor((y - origin[1]) / r))
    col = int(math.floor((x - origin[0]) / r))
    return min(max(row, 0), shape[0] - 1), min(max(col, 0), shape[1] - 1)


def _sample(values: np.ndarray, origin: tuple[float, float], r: float, xy: np.ndarray, fill: float) -> np.ndarray:
    """``values`` at the world points ``xy`` (``(M, 2)``), ``fill`` outside."""
    rows, cols = values.shape
    row = np.floor((xy[:, 1] - origin[1]) / r).astype(int)
    col = np.floor((xy[:, 0] - origin[0]) / r).astype(int)
    inside = (row >= 0) & (row < rows) & (col >= 0) & (col < cols)
    out = np.full(len(xy), fill, np.float64)
    out[inside] = values[row[inside], col[inside]]
    return out


@dataclasses.dataclass(frozen=True)
class _Layer:
    """A map layer on its lattice: ``values`` ``(rows, cols)``, the min corner of cell ``[0, 0]``
    ``origin`` (m) and the cell side ``r`` (m)."""

    values: np.ndarray
    origin: tuple[float, float]
    r: float

    def at(self, xy: np.ndarray, fill: float) -> np.ndarray:
        """:func:`_sample` of the layer at the world points ``xy``."""
        return _sample(self.values, self.origin, self.r, xy, fill)


class PlannerParticipant:
    """The planner's session, subscriptions and replans.

    Args:
        connect: the service's endpoint.
        keys: the service's resolved keys (``costmap``, ``latest``).
        goal_xy: the goal, m.
        options: how to plan.
    """

    def __init__(self, connect: str, keys: dict[str, str], goal_xy: tuple[float, float],
                 options: PlannerOptions) -> None:
        self.keys = keys
        self.goal_xy = (float(goal_xy[0]), float(goal_xy[1]))
        self.options = options
        self.session = zenoh.open(endpoints_config(connect=[connect]))
        self._lock = threading.Lock()
        self._costmap_payload: bytes | None = None
        self.costmaps_received = 0
        self.costmap: Costmap | None = None  # the newest decoded, as planned on
        self._sub = self.session.declare_subscriber(keys["costmap"], self._on_costmap)

    def _on_costmap(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self._costmap_payload = sample.payload.to_bytes()
            self.costmaps_received += 1

    def newest_costmap(self) -> Costmap | None:
        """The newest costmap received (decoded once), or None before the first."""
        with self._lock:
            payload, self._costmap_payload = self._costmap_payload, None
        if payload is not None:
            try:
                self.costmap = Costmap.from_cdr(payload)
            except ClientError:
                pass  # keep the last good one; a bad message is not a reason to stop
        return self.costmap

    def known_lethal(self, x_m: float, y_m: float) -> bool:
        """The newest costmap says ``(x_m, y_m)`` is lethal (the vehicle's last check before a move)."""
        cm = self.costmap
        return cm is not None and cm.value(x_m, y_m) >= LETHAL

    def replan(self, x_m: float, y_m: float, yaw_rad: float) -> PlanResult:
        """A path from the vehicle's pose to the goal on the newest map."""
        t0 = time.perf_counter()
        try:
            result = self._plan_headings(x_m, y_m, yaw_rad) if self.options.mode == HEADINGS \
                else self._plan_isotropic(x_m, y_m)
        except ClientError as exc:
            result = PlanResult("no_map", str(exc))
        return dataclasses.replace(result, planning_s=time.perf_counter() - t0)

    def _finish(self, cells: list[tuple[int, int]], r: float, xy: tuple[float, float], speed: _Layer | None,
                cost_s: float, stamp_ns: int) -> PlanResult:
        """The plan of ``cells`` (the planner's lattice, cells ``r`` m) from the vehicle at ``xy``, m,
        with the speed caps of ``speed`` along it (NaN: none known)."""
        x, y = xy
        # The path is the planned steps laid from where the vehicle is, not the cells' centres: a
        # vehicle off the lattice by a fraction of a cell would otherwise steer to each centre,
        # tens of degrees off the heading the plan allows (all that matters on a hillside).
        steps = np.diff(np.asarray(cells, np.float64).reshape(-1, 2), axis=0)[:, ::-1] * r
        path = np.vstack([[x, y], (x, y) + np.cumsum(steps, axis=0)]) if len(steps) else np.array([[x, y]])
        gx, gy = self.goal_xy
        if math.hypot(path[-1, 0] - gx, path[-1, 1] - gy) <= 1.5 * r:
            path = np.vstack([path, [gx, gy]])
        caps = np.full(len(path), np.nan) if speed is None else speed.at(path, np.nan)
        return PlanResult("ok", "", path, caps, cost_s, 0.0, stamp_ns)

    def _plan_isotropic(self, x: float, y: float) -> PlanResult:
        cm = self.newest_costmap()
        if cm is None:
            return PlanResult("no_map", f"no costmap received yet on {self.keys['costmap']}")
        costs = dataclasses.replace(self.options.costs, use_slope_cost=self.options.mode != SLOPES_IGNORED)
        speed = speed_origin = None
        r = cm.resolution_m
        if self.options.mode == ISOTROPIC:
            m = latest(self.session, self.keys["latest"], layers=[SPEED_LIMIT], timeout_s=5.0)
            speed, speed_origin = m.layer(SPEED_LIMIT), m.origin_m
        on_lattice = None
        if speed is not None:  # the speed map may be one update apart: take it cell by cell in world terms
            rows, cols = cm.cost.shape
            yy, xx = np.mgrid[0:rows, 0:cols]
            centres = np.stack([cm.origin_m[0] + (xx.ravel() + 0.5) * r, cm.origin_m[1] + (yy.ravel() + 0.5) * r], 1)
            on_lattice = _sample(speed, speed_origin, r, centres, np.nan).reshape(rows, cols)
        times = cell_times(cm.cost, r, costs, on_lattice)
        start = _window_cell(x, y, cm.origin_m, r, cm.cost.shape)
        goal = _window_cell(*self.goal_xy, cm.origin_m, r, cm.cost.shape)
        times = free_start(times, start, cm.cost)
        found = shortest_path(times, start, goal, r)
        if found is None:
            why = ("the goal is on a lethal cell or within the footprint of one"
                   if not math.isfinite(times[goal]) else "every way to the goal crosses a lethal cell")
            return PlanResult("no_path", why, map_stamp_ns=cm.stamp_ns)
        cells, cost_s = found
        speed_layer = None if speed is None else _Layer(speed, speed_origin or cm.origin_m, r)
        return self._finish(cells, r, (x, y), speed_layer, cost_s, cm.stamp_ns)

    def _plan_headings(self, x: float, y: float, yaw: float) -> PlanResult:
        m = latest(self.session, self.keys["latest"], layers=[HEADINGS_BLOCKED, SPEED_LIMIT], timeout_s=5.0)
        self.newest_costmap()
        if m.heading_bins is None:
            return PlanResult("no_map", "the map does not say its heading_bins")
        o = self.options
        inputs = heading_inputs(m.layer(HEADINGS_BLOCKED), m.layer(SPEED_LIMIT), m.heading_bins, m.resolution_m,
                                factor=o.coarsen, footprint_radius_m=o.costs.footprint_radius_m,
                                unknown_speed_mps=o.unknown_speed_mps)
        speed = np.minimum(inputs.speed_mps, o.costs.nominal_speed_mps)
        shape = inputs.known.shape
        start_rc = _window_cell(x, y, m.origin_m, inputs.resolution_m, shape)
        # The vehicle is where it is: it may leave its cell along any heading the next cell allows.
        inputs.allowed[:, start_rc[0], start_rc[1]] = True
        if not speed[start_rc] > 0:
            speed[start_rc] = o.unknown_speed_mps
        steps = step_costs(inputs.allowed, speed, inputs.resolution_m)
        goal_rc = _window_cell(*self.goal_xy, m.origin_m, inputs.resolution_m, shape)
        n = m.heading_bins
        k = int(round((yaw % (2 * math.pi)) / (2 * math.pi / n))) % n
        to_go = cost_to_go(steps, goal_rc, o.turn_s)
        path = plan(steps, (*start_rc, k), goal_rc, o.turn_s, to_go=to_go)
        if path is None:
            return PlanResult("no_path", "no sequence of allowed headings reaches the goal",
                              map_stamp_ns=m.stamp_ns)
        return self._finish(path.cells, inputs.resolution_m, (x, y),
                            _Layer(inputs.speed_mps, m.origin_m, inputs.resolution_m), path.cost_s, m.stamp_ns)

    def close(self) -> None:
        try:
            self.session.close()
        except zenoh.ZError:
            pass


def describe(options: PlannerOptions) -> dict[str, Any]:
    """The planner's settings, for the report."""
    return {"mode": options.mode, **dataclasses.asdict(options.costs), "turn_s": options.turn_s,
            "coarsen": options.coarsen, "unknown_speed_mps": options.unknown_speed_mps}
