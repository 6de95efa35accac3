"""Shortest-time paths over (cell, heading): where the map says which headings a cell allows.

An isotropic planner cannot use ``headings_blocked``: a hillside may be crossed along its fall line
and not across it. This planner's state is a cell and one of N heading bins (the map's, 2 pi k / N
from +x counter-clockwise). From a state the vehicle either moves one step along its heading, to
the neighbour of the 16-neighbourhood nearest that heading, or turns in place by one bin. A step
is allowed when its heading bin is allowed at both ends (and, for the two-cell steps, at the cell
it passes); it costs its length over the slower end's speed. A turn costs ``turn_s``.

The cost-to-go field of every state is found by value iteration on numpy arrays ``(N, H, W)``
(each sweep relaxes every state at once), so there is no per-state Python loop; the path is then
read off it greedily from the start, one state per step.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from slopemap.core import grid

#: (d_col, d_row) of the steps along headings 0, 22.5, ..., 337.5 deg: the 16-neighbourhood, whose
#: directions are within 4 deg of the bins' (26.6 deg for 22.5 deg, and so on).
_STEPS_16 = ((1, 0), (2, 1), (1, 1), (1, 2), (0, 1), (-1, 2), (-1, 1), (-2, 1),
             (-1, 0), (-2, -1), (-1, -1), (-1, -2), (0, -1), (1, -2), (1, -1), (2, -1))


def heading_steps(heading_bins: int) -> tuple[tuple[int, int], ...]:
    """``(d_col, d_row)`` of one step along each heading bin; bins must be 4, 8 or 16."""
    if heading_bins not in (4, 8, 16):
        raise ValueError(f"heading_bins must be 4, 8 or 16 for the 16-neighbourhood steps, got {heading_bins}")
    return _STEPS_16[:: 16 // heading_bins]


@dataclasses.dataclass(frozen=True)
class HeadingPath:
    """A planned path: one ``(row, col, heading bin)`` per state, start first, and its cost, s."""

    states: tuple[tuple[int, int, int], ...]
    cost_s: float

    @property
    def cells(self) -> list[tuple[int, int]]:
        """The cells along the path, repeats (turns in place) removed."""
        out: list[tuple[int, int]] = []
        for r, c, _ in self.states:
            if not out or out[-1] != (r, c):
                out.append((r, c))
        return out


def step_costs(allowed: np.ndarray, speed_mps: np.ndarray, resolution_m: float) -> np.ndarray:
    """Time of one step from each cell along each heading, s; inf where the step is not allowed.

    Args:
        allowed: ``(N, H, W)`` bool, heading bin k allowed at the cell.
        speed_mps: ``(H, W)`` float, the speed the vehicle may drive there, m/s (<= 0 or NaN: not at all).
        resolution_m: cell side, m.

    Returns:
        ``(N, H, W)`` float64.
    """
    n = allowed.shape[0]
    speed = np.where(np.isfinite(speed_mps) & (speed_mps > 0), speed_mps, 0.0)
    out = np.empty(allowed.shape, np.float64)
    for k, (dc, dr) in enumerate(heading_steps(n)):
        ok = allowed[k] & grid.shift_window(allowed[k], dc, dr, False)
        if abs(dc) == 2 or abs(dr) == 2:  # a two-cell step passes the cell half way
            ok &= grid.shift_window(allowed[k], int(math.copysign(1, dc)) if dc else 0,
                           int(math.copysign(1, dr)) if dr else 0, False)
        slower = np.minimum(speed, grid.shift_window(speed, dc, dr, 0.0))
        with np.errstate(divide="ignore"):
            t = math.hypot(dc, dr) * resolution_m / slower
        out[k] = np.where(ok & (slower > 0), t, np.inf)
    return out


def cost_to_go(steps_s: np.ndarray, goal_rc: tuple[int, int], turn_s: float, *,
               max_sweeps: int | None = None) -> np.ndarray:
    """The least time from every (heading, cell) state to the goal cell (any heading), s.

    Args:
        steps_s: ``(N, H, W)`` step times from :func:`step_costs`.
        goal_rc: ``(row, col)`` of the goal.
        turn_s: time of a turn in place by one heading bin, s (> 0).
        max_sweeps: bound on the value-iteration sweeps (default: enough for any path).

    Returns:
        ``(N, H, W)`` float64, inf where the goal cannot be reached.
    """
    n, rows, cols = steps_s.shape
    if not turn_s > 0:
        raise ValueError(f"turn_s must be > 0, got {turn_s}")
    steps = heading_steps(n)
    t = np.full(steps_s.shape, np.inf)
    t[:, goal_rc[0], goal_rc[1]] = 0.0
    sweeps = max_sweeps if max_sweeps is not None else 4 * (rows + cols) + 4 * n
    for _ in range(sweeps):
        before = t.copy()
        for k, (dc, dr) in enumerate(steps):  # move along k, then go on from the cell reached
            np.minimum(t[k], steps_s[k] + grid.shift_window(t[k], dc, dr, np.inf), out=t[k])
        # Turns, one bin per sweep: further turns come with the next sweeps, as longer paths do.
        np.minimum(t, np.minimum(np.roll(t, 1, axis=0), np.roll(t, -1, axis=0)) + turn_s, out=t)
        if np.array_equal(t, before):
            break
    return t


def plan(steps_s: np.ndarray, start: tuple[int, int, int], goal_rc: tuple[int, int], turn_s: float,
         to_go: np.ndarray | None = None) -> HeadingPath | None:
    """The shortest-time path from ``start`` = ``(row, col, heading bin)`` to the goal cell, or None
    when no allowed path reaches it (the caller decides: stop, or plan again on a fresher map)."""
    n = steps_s.shape[0]
    t = cost_to_go(steps_s, goal_rc, turn_s) if to_go is None else to_go
    r, c, k = start
    if not math.isfinite(t[k, r, c]):
        return None
    states = [(r, c, k)]
    steps = heading_steps(n)
    while (r, c) != tuple(goal_rc):
        dc, dr = steps[k]
        options = [(steps_s[k, r, c] + t[k, r + dr, c + dc], (r + dr, c + dc, k))
                   if 0 <= r + dr < t.shape[1] and 0 <= c + dc < t.shape[2] else (math.inf, None)]
        for kk in ((k + 1) % n, (k - 1) % n):
            options.append((turn_s + t[kk, r, c], (r, c, kk)))
        best, state = min(options, key=lambda o: o[0])
        if state is None or not math.isfinite(best) or len(states) > 4 * t.size:
            return None  # cannot happen on a converged field; never loop forever
        r, c, k = state
        states.append(state)
    return HeadingPath(tuple(states), float(t[start[2], start[0], start[1]]))


def allowed_from_bits(blocked_bits: np.ndarray, heading_bins: int, known: np.ndarray) -> np.ndarray:
    """``(N, H, W)`` bool of the headings a map allows: bit k clear where known; every heading where
    unknown (the vehicle must explore to see past what it has not seen; price unknown cells through
    their speed)."""
    bits = np.asarray(blocked_bits, np.uint32)
    k = np.arange(heading_bins, dtype=np.uint32)[:, None, None]
    return (((bits[None] >> k) & 1) == 0) | ~np.asarray(known, bool)[None]
