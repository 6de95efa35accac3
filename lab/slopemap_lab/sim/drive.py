"""A vehicle driving a scene's path, with a LiDAR on top.

The vehicle follows the path's polyline at constant speed and stops at its end. Its pose is the
base frame on the ground: position ``(x, y, ground(x, y))``, yaw along the path (the chord over
+-1 m of path, so corners turn smoothly), and optionally pitch and roll from the ground's gradient
under it. Clouds are cast from the true pose (with ``lidar.sweep_s > 0``, each column from the
true pose of its instant, as a spinning sensor on a moving vehicle fires); the reported pose can
carry noise, as a real localisation does.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from typing import NamedTuple

import numpy as np

from slopemap.core.pose import Pose, quaternion_multiply
from slopemap_lab.sim.lidar import LidarOptions, Scan, scan
from slopemap_lab.sim.scenes import HeightFn, Scene

_NS = 1_000_000_000


@dataclasses.dataclass(frozen=True)
class PoseNoise:
    """Independent Gaussian noise on every reported pose.

    Attributes:
        position_m: standard deviation per axis of x and y, m.
        height_m: standard deviation of z, m.
        yaw_deg: standard deviation of yaw, deg.
        pitch_roll_deg: standard deviation of pitch and of roll, deg.
    """

    position_m: float = 0.0
    height_m: float = 0.0
    yaw_deg: float = 0.0
    pitch_roll_deg: float = 0.0

    @property
    def is_zero(self) -> bool:
        return not (self.position_m or self.height_m or self.yaw_deg or self.pitch_roll_deg)


class Frame(NamedTuple):
    """One LiDAR revolution: ``stamp_ns``, the reported vehicle ``pose``, the cloud ``xyz``
    (float32 ``(N, 3)``, map frame) and its ``roughness`` (float32 ``(N,)``)."""

    stamp_ns: int
    pose: Pose
    xyz: np.ndarray
    roughness: np.ndarray


def ypr_quaternion(yaw: float, pitch: float, roll: float) -> tuple[float, float, float, float]:
    """Quaternion ``(x, y, z, w)`` of ``Rz(yaw) Ry(pitch) Rx(roll)``, rad."""
    qz = (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
    qy = (0.0, math.sin(pitch / 2), 0.0, math.cos(pitch / 2))
    qx = (math.sin(roll / 2), 0.0, 0.0, math.cos(roll / 2))
    return quaternion_multiply(quaternion_multiply(qz, qy), qx)


def ground_attitude(ground: HeightFn, x_m: float, y_m: float, yaw_rad: float,
                    wheelbase_m: float = 2.0) -> tuple[float, float, float]:
    """``(z, pitch, roll)`` of a vehicle standing on ``ground`` at ``(x_m, y_m)`` heading ``yaw_rad``:
    z in m, pitch and roll in rad (the ROS convention: pitch < 0 nose up, roll > 0 left side up),
    from the ground's grade over ``wheelbase_m`` along and across the heading."""
    g = ground
    z = float(g(np.array(x_m), np.array(y_m)))
    h = wheelbase_m / 2
    fx, fy = math.cos(yaw_rad), math.sin(yaw_rad)
    lx, ly = -fy, fx
    along = float(g(np.array(x_m + h * fx), np.array(y_m + h * fy))
                  - g(np.array(x_m - h * fx), np.array(y_m - h * fy))) / (2 * h)
    across = float(g(np.array(x_m + h * lx), np.array(y_m + h * ly))
                   - g(np.array(x_m - h * lx), np.array(y_m - h * ly))) / (2 * h)
    return z, -math.atan(along), math.atan(across)


@dataclasses.dataclass(frozen=True, eq=False)
class Drive:
    """A vehicle on ``scene``'s path.

    Attributes:
        scene: the terrain and path.
        speed_mps: constant speed along the path, m/s (> 0).
        lidar: the sensor.
        lidar_rate_hz: revolutions per second.
        follow_terrain: pitch and roll with the ground under the vehicle (else level).
        wheelbase_m: span over which the ground's grade is taken for pitch and roll, m.
        pose_noise: noise on the reported poses.
        start_ns: stamp of t = 0.
        seed: seed of every noise source (clouds and poses).
    """

    scene: Scene
    speed_mps: float = 3.0
    lidar: LidarOptions = LidarOptions()
    lidar_rate_hz: float = 10.0
    follow_terrain: bool = True
    wheelbase_m: float = 2.0
    pose_noise: PoseNoise = PoseNoise()
    start_ns: int = 0
    seed: int = 0

    def __post_init__(self) -> None:
        if not self.speed_mps > 0:
            raise ValueError(f"speed_mps must be > 0, got {self.speed_mps!r}")
        if not self.lidar_rate_hz > 0:
            raise ValueError(f"lidar_rate_hz must be > 0, got {self.lidar_rate_hz!r}")

    @property
    def _vertices(self) -> tuple[np.ndarray, np.ndarray]:
        pts = np.asarray(self.scene.path, dtype=np.float64)
        cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
        return pts, cum

    @property
    def path_length_m(self) -> float:
        return float(self._vertices[1][-1])

    @property
    def duration_s(self) -> float:
        """Time to drive the whole path, s."""
        return self.path_length_m / self.speed_mps

    def point_at(self, s_m: np.ndarray | float) -> np.ndarray:
        """``(x, y)`` at arc length ``s_m`` (clamped to the path), shape ``(..., 2)``."""
        pts, cum = self._vertices
        s = np.clip(np.asarray(s_m, dtype=np.float64), 0.0, cum[-1])
        return np.stack([np.interp(s, cum, pts[:, 0]), np.interp(s, cum, pts[:, 1])], axis=-1)

    def true_pose(self, stamp_ns: int) -> Pose:
        """The vehicle's exact base pose at ``stamp_ns``."""
        t = (stamp_ns - self.start_ns) / _NS
        s = self.speed_mps * max(0.0, t)
        length = self.path_length_m
        s = min(s, length)
        x, y = self.point_at(s)
        a, b = self.point_at(max(0.0, s - 1.0)), self.point_at(min(length, s + 1.0))
        yaw = math.atan2(b[1] - a[1], b[0] - a[0])
        z, pitch, roll = ground_attitude(self.scene.ground, float(x), float(y), yaw, self.wheelbase_m)
        if not self.follow_terrain:
            pitch = roll = 0.0
        return Pose(int(stamp_ns), (float(x), float(y), z), ypr_quaternion(yaw, pitch, roll))

    def reported_pose(self, stamp_ns: int, rng: np.random.Generator | None = None) -> Pose:
        """The pose a localisation would report: :meth:`true_pose` plus :attr:`pose_noise`."""
        pose = self.true_pose(stamp_ns)
        n = self.pose_noise
        if n.is_zero:
            return pose
        rng = np.random.default_rng([self.seed, int(stamp_ns) & 0xFFFF_FFFF_FFFF_FFFF]) if rng is None else rng
        dx, dy = rng.normal(0.0, n.position_m, 2) if n.position_m else (0.0, 0.0)
        dz = rng.normal(0.0, n.height_m) if n.height_m else 0.0
        dyaw = math.radians(rng.normal(0.0, n.yaw_deg)) if n.yaw_deg else 0.0
        dp, dr = (np.radians(rng.normal(0.0, n.pitch_roll_deg, 2)) if n.pitch_roll_deg else (0.0, 0.0))
        q = quaternion_multiply(pose.orientation, ypr_quaternion(dyaw, float(dp), float(dr)))
        x, y, z = pose.position
        return Pose(pose.stamp_ns, (x + float(dx), y + float(dy), z + float(dz)), q)

    def poses(self, t0_ns: int, t1_ns: int, rate_hz: float = 50.0) -> list[Pose]:
        """Reported poses at ``rate_hz`` on ``[t0_ns, t1_ns]`` (for a service's pose buffer)."""
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz!r}")
        period = int(round(_NS / rate_hz))
        first = self.start_ns + -(-(t0_ns - self.start_ns) // period) * period
        return [self.reported_pose(t) for t in range(first, t1_ns + 1, period)]

    def stamps(self, seconds: float | None = None) -> list[int]:
        """Cloud stamps at ``lidar_rate_hz`` for ``seconds`` (default: until the end of the path), ns."""
        seconds = self.duration_s if seconds is None else seconds
        period = int(round(_NS / self.lidar_rate_hz))
        count = int(math.floor(seconds * _NS / period + 1e-9)) + 1
        return [self.start_ns + k * period for k in range(count)]

    def is_wild(self, k: int) -> bool:
        """Whether cloud ``k`` carries wild points: exactly ``lidar.wild_cloud_fraction`` of every
        run of clouds, spread evenly (cloud k when ``floor((k + 1) f)`` steps up)."""
        f = self.lidar.wild_cloud_fraction
        return math.floor((k + 1) * f + 1e-9) > math.floor(k * f + 1e-9)

    def scans(self, seconds: float | None = None) -> Iterator[tuple[int, Scan]]:
        """``(stamp_ns, scan)`` at ``lidar_rate_hz``: each cast from the true pose (of each column's
        instant when ``lidar.sweep_s > 0``), wild points in :meth:`is_wild` clouds."""
        rng = np.random.default_rng(self.seed)
        for k, stamp in enumerate(self.stamps(seconds)):
            yield stamp, scan(self.scene, self.true_pose(stamp), self.lidar, rng, pose_at=self.true_pose,
                              wild=self.is_wild(k))

    def frames(self, seconds: float | None = None) -> Iterator[Frame]:
        """Clouds at ``lidar_rate_hz`` for ``seconds`` (default: until the end of the path)."""
        for stamp, cloud in self.scans(seconds):
            yield Frame(stamp, self.reported_pose(stamp), cloud.xyz, cloud.roughness)


def drive(scene: Scene, *, seconds: float | None = None, speed_mps: float = 3.0,
          lidar: LidarOptions = LidarOptions(), lidar_rate_hz: float = 10.0, seed: int = 0,
          start_ns: int = 0) -> Iterator[Frame]:
    """Shorthand for ``Drive(scene, ...).frames(seconds)``: a vehicle following the terrain, its
    poses reported exactly. For pose noise, a level vehicle or another wheelbase, make the
    :class:`Drive` and call its :meth:`~Drive.frames`."""
    return Drive(scene, speed_mps=speed_mps, lidar=lidar, lidar_rate_hz=lidar_rate_hz, start_ns=start_ns,
                 seed=seed).frames(seconds)
