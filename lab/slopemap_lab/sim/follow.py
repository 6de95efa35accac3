"""A simulated vehicle that follows the path a planner hands it, on a scene's ground.

The vehicle is skid-steered: it turns in place when the path turns sharply, and otherwise drives
at the lowest of its top speed and the speed limits the planner gave along the next metres of
path (a vehicle brakes before a slow cell, not on it). It steers by pure pursuit towards the
point one look-ahead distance down the path from where it is, its yaw rate bounded. Pitch and
roll come from the ground under it (:func:`slopemap_lab.sim.drive.ground_attitude`), so the track
says what the vehicle felt.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from slopemap.core.pose import Pose
from slopemap_lab.sim.drive import ground_attitude, ypr_quaternion
from slopemap_lab.sim.scenes import Scene


@dataclasses.dataclass(frozen=True)
class FollowerParams:
    """How the vehicle drives a path.

    Attributes:
        max_speed_mps: top speed, m/s (> 0).
        lookahead_m: pure-pursuit look-ahead, m (> 0): shorter follows corners closer.
        max_yaw_rate_deg_s: turn rate, deg/s (> 0).
        turn_in_place_deg: heading error above which the vehicle stops and turns, deg.
        brake_ahead_m: the speed is capped by the path's limits over this much path ahead, m.
        wheelbase_m: span over which pitch and roll are taken from the ground, m.
    """

    max_speed_mps: float = 3.0
    lookahead_m: float = 1.0
    max_yaw_rate_deg_s: float = 90.0
    turn_in_place_deg: float = 30.0
    brake_ahead_m: float = 2.0
    wheelbase_m: float = 2.0

    def __post_init__(self) -> None:
        for name in ("max_speed_mps", "lookahead_m", "max_yaw_rate_deg_s", "turn_in_place_deg", "wheelbase_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be > 0, got {value!r}")


class TrackPoint(NamedTuple):
    """Where the vehicle was: ``t_s`` since the start, ``x_m``, ``y_m``, ``z_m``, ``yaw_rad``,
    ``pitch_rad`` and ``roll_rad`` (ROS convention), ``speed_mps``."""

    t_s: float
    x_m: float
    y_m: float
    z_m: float
    yaw_rad: float
    pitch_rad: float
    roll_rad: float
    speed_mps: float


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class PathFollower:
    """The vehicle: its state, the path it follows, and its track.

    Args:
        scene: the ground it drives on.
        start_xy: ``(x, y)``, m.
        start_yaw_rad: heading at the start, rad from +x counter-clockwise.
        params: how it drives.
        start_ns: the stamp of t = 0, ns.
    """

    def __init__(self, scene: Scene, start_xy: tuple[float, float], start_yaw_rad: float,
                 params: FollowerParams = FollowerParams(), start_ns: int = 0) -> None:
        self.scene = scene
        self.params = params
        self.start_ns = int(start_ns)
        self.x, self.y, self.yaw = float(start_xy[0]), float(start_xy[1]), float(start_yaw_rad)
        self.t_s = 0.0
        self.speed_mps = 0.0
        self._path = np.empty((0, 2))
        self._caps = np.empty(0)
        self._cum = np.empty(0)
        self.track: list[TrackPoint] = [self._point()]

    def set_path(self, path_xy: np.ndarray, speed_caps_mps: np.ndarray | None = None) -> None:
        """Follow ``path_xy`` (``(M, 2)`` m, from near the vehicle to the goal) from now on, capped by
        ``speed_caps_mps`` (``(M,)`` m/s per waypoint; None: top speed). An empty path stops it."""
        path = np.asarray(path_xy, np.float64).reshape(-1, 2)
        caps = (np.full(len(path), self.params.max_speed_mps) if speed_caps_mps is None
                else np.nan_to_num(np.asarray(speed_caps_mps, np.float64), nan=self.params.max_speed_mps))
        if caps.shape != (len(path),):
            raise ValueError(f"speed_caps_mps must have one value per waypoint ({len(path)}), got {caps.shape}")
        self._path, self._caps = path, np.minimum(caps, self.params.max_speed_mps)
        seg = np.hypot(*np.diff(path, axis=0).T) if len(path) > 1 else np.empty(0)
        self._cum = np.concatenate([[0.0], np.cumsum(seg)]) if len(path) else np.empty(0)

    def stop(self) -> None:
        """Drop the path: the vehicle stands until it is handed another."""
        self.set_path(np.empty((0, 2)))

    @property
    def has_path(self) -> bool:
        return len(self._path) > 0

    def _along(self) -> float:
        """Arc length of the path point nearest the vehicle, m."""
        p = self._path
        if len(p) == 1:
            return 0.0
        a, b = p[:-1], p[1:]
        d = b - a
        denom = np.maximum((d * d).sum(axis=1), 1e-12)
        u = np.clip(((np.array([self.x, self.y]) - a) * d).sum(axis=1) / denom, 0.0, 1.0)
        near = a + u[:, None] * d
        i = int(np.argmin(np.hypot(near[:, 0] - self.x, near[:, 1] - self.y)))
        return float(self._cum[i] + u[i] * math.sqrt(denom[i]))

    def _at(self, s_m: float) -> tuple[float, float]:
        s = min(max(s_m, 0.0), float(self._cum[-1]))
        return float(np.interp(s, self._cum, self._path[:, 0])), float(np.interp(s, self._cum, self._path[:, 1]))

    def step(self, dt_s: float, may_enter: Callable[[float, float], bool] | None = None) -> TrackPoint:
        """Drive ``dt_s`` seconds along the path; a move whose end ``may_enter(x, y)`` refuses is not
        made (the vehicle stops where it is). Returns the new track point."""
        p = self.params
        speed = 0.0
        if self.has_path:
            s = self._along()
            tx, ty = self._at(s + p.lookahead_m)
            err = _wrap(math.atan2(ty - self.y, tx - self.x) - self.yaw) if (tx, ty) != (self.x, self.y) else 0.0
            turn = max(-1.0, min(1.0, err / max(1e-9, math.radians(p.max_yaw_rate_deg_s) * dt_s)))
            self.yaw = _wrap(self.yaw + turn * math.radians(p.max_yaw_rate_deg_s) * dt_s)
            remaining = float(self._cum[-1]) - s
            # The waypoint the vehicle is past (its segment's cap) and those within brake_ahead_m.
            i0 = max(0, int(np.searchsorted(self._cum, s + 1e-9, side="right")) - 1)
            i1 = max(i0 + 1, int(np.searchsorted(self._cum, s + p.brake_ahead_m, side="right")))
            cap = float(self._caps[i0:i1].min())
            if abs(err) <= math.radians(p.turn_in_place_deg):
                speed = max(0.0, min(p.max_speed_mps, cap, remaining / dt_s))
            nx = self.x + speed * dt_s * math.cos(self.yaw)
            ny = self.y + speed * dt_s * math.sin(self.yaw)
            if speed > 0 and may_enter is not None and not may_enter(nx, ny):
                speed, nx, ny = 0.0, self.x, self.y
            self.x, self.y = nx, ny
        self.speed_mps = speed
        self.t_s += dt_s
        point = self._point()
        self.track.append(point)
        return point

    def _point(self) -> TrackPoint:
        z, pitch, roll = ground_attitude(self.scene.ground, self.x, self.y, self.yaw, self.params.wheelbase_m)
        return TrackPoint(self.t_s, self.x, self.y, z, self.yaw, pitch, roll, self.speed_mps)

    def pose(self) -> Pose:
        """The vehicle's true base pose now (stamp ``start_ns + t``)."""
        tp = self.track[-1]
        stamp = self.start_ns + int(round(tp.t_s * 1e9))
        return Pose(stamp, (tp.x_m, tp.y_m, tp.z_m), ypr_quaternion(tp.yaw_rad, tp.pitch_rad, tp.roll_rad))


def track_length_m(track: list[TrackPoint]) -> float:
    """Length of the driven track, m."""
    xy = np.array([(p.x_m, p.y_m) for p in track])
    return float(np.hypot(*np.diff(xy, axis=0).T).sum()) if len(xy) > 1 else 0.0
