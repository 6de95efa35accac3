"""A spinning multi-ring LiDAR, ray-cast over a scene's surface with occlusion.

Every ray marches along range in fixed steps, all rays of a chunk at once (a ``(rays, samples)``
block per iteration; rays that hit drop out), against the scene's sampled surface grid. The first
sample below the surface brackets the hit with the sample before it; two secant steps on the exact
surface function then place the point. Rays start where they first dip below the highest surface
of the scene and stop where they leave the scene, pass the lowest surface, or reach
``max_range_m``, so upward rays over low terrain cost nothing.

Frames: the vehicle pose is on the ground (base frame, x forward, z up); the sensor sits
``mount_height_m`` above it along the vehicle's z axis, with the same orientation. Points come out
in the map frame (ENU).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from slopemap.core.pose import Pose, quaternion_to_matrix
from slopemap_lab.sim.scenes import Scene


@dataclasses.dataclass(frozen=True)
class LidarOptions:
    """The sensor.

    Attributes:
        rings: number of laser rings, spread evenly over the vertical field of view.
        fov_min_deg, fov_max_deg: elevation of the lowest and highest ring, deg.
        azimuth_step_deg: horizontal angle between firings, deg.
        max_range_m, min_range_m: returns outside this range are lost, m.
        range_noise_m: standard deviation of the range noise, m.
        mount_height_m: sensor height above the vehicle's base frame, m.
        march_step_m: range step of the ray march, m (features thinner than this can be missed).
        roughness_full_height_m: canopy height at which roughness saturates at 1, m.
        roughness_noise: standard deviation of the noise on roughness (folded to >= 0).
        dropout: fraction of returns lost at random.
    """

    rings: int = 64
    fov_min_deg: float = -25.0
    fov_max_deg: float = 3.0
    azimuth_step_deg: float = 0.3
    max_range_m: float = 50.0
    min_range_m: float = 1.0
    range_noise_m: float = 0.02
    mount_height_m: float = 2.0
    march_step_m: float = 0.15
    roughness_full_height_m: float = 1.0
    roughness_noise: float = 0.02
    dropout: float = 0.0

    def __post_init__(self) -> None:
        if not (isinstance(self.rings, int) and self.rings >= 1):
            raise ValueError(f"rings must be an integer >= 1, got {self.rings!r}")
        if not -90 < self.fov_min_deg <= self.fov_max_deg < 90:
            raise ValueError(f"fov_min_deg <= fov_max_deg within (-90, 90) deg required, got "
                             f"{self.fov_min_deg!r}, {self.fov_max_deg!r}")
        if not 0 < self.azimuth_step_deg <= 90:
            raise ValueError(f"azimuth_step_deg must be in (0, 90] deg, got {self.azimuth_step_deg!r}")
        if not 0 <= self.min_range_m < self.max_range_m:
            raise ValueError(f"0 <= min_range_m < max_range_m required, got "
                             f"{self.min_range_m!r}, {self.max_range_m!r}")
        for name in ("range_noise_m", "roughness_noise", "mount_height_m"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if not self.march_step_m > 0:
            raise ValueError(f"march_step_m must be > 0 m, got {self.march_step_m!r}")
        if not self.roughness_full_height_m > 0:
            raise ValueError(f"roughness_full_height_m must be > 0 m, got {self.roughness_full_height_m!r}")
        if not 0 <= self.dropout < 1:
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout!r}")

    @property
    def elevations_rad(self) -> np.ndarray:
        """Ring elevations, rad, lowest first."""
        return np.radians(np.linspace(self.fov_min_deg, self.fov_max_deg, self.rings))

    @property
    def azimuths_rad(self) -> np.ndarray:
        """Firing azimuths in the sensor frame, rad, from 0 (forward) counter-clockwise."""
        n = max(1, int(round(360.0 / self.azimuth_step_deg)))
        return np.arange(n) * (2 * math.pi / n)

    @property
    def rays(self) -> int:
        """Rays per revolution (upper bound on the points per scan)."""
        return self.rings * len(self.azimuths_rad)


@dataclasses.dataclass(frozen=True)
class Scan:
    """One revolution's returns.

    Attributes:
        xyz: float32 ``(N, 3)``, map frame, m.
        roughness: float32 ``(N,)`` in [0, 1].
        ring: uint16 ``(N,)``, ring index (0 = lowest).
        range_m: float32 ``(N,)``, measured range, m.
        origin: the sensor position, map frame, m.
    """

    xyz: np.ndarray
    roughness: np.ndarray
    ring: np.ndarray
    range_m: np.ndarray
    origin: tuple[float, float, float]

    def __len__(self) -> int:
        return len(self.xyz)


def sensor_pose(vehicle: Pose, mount_height_m: float) -> Pose:
    """The sensor's pose: ``mount_height_m`` above ``vehicle`` along its z axis, same orientation."""
    r = vehicle.rotation_matrix()
    p = np.asarray(vehicle.position, dtype=np.float64) + r[:, 2] * mount_height_m
    return Pose(vehicle.stamp_ns, (float(p[0]), float(p[1]), float(p[2])), vehicle.orientation)


def to_frame(xyz_map: np.ndarray, pose: Pose) -> np.ndarray:
    """Map-frame points ``(N, 3)`` expressed in ``pose``'s frame (the inverse of
    :func:`slopemap.core.pose.transform_points`); float64."""
    r = quaternion_to_matrix(pose.orientation)
    return (np.asarray(xyz_map, dtype=np.float64) - np.asarray(pose.position)) @ r


def scan(scene: Scene, vehicle: Pose, options: LidarOptions = LidarOptions(),
         rng: np.random.Generator | None = None, *, chunk_rays: int = 16384,
         block_samples: int = 48) -> Scan:
    """Ray-cast one revolution from ``vehicle`` (base pose on the ground) over ``scene``.

    Args:
        scene: the terrain.
        vehicle: base pose; the sensor is :func:`sensor_pose` of it.
        options: the sensor.
        rng: noise source (a fixed-seed generator when None, so scans are reproducible).
        chunk_rays: rays marched together (memory ~ chunk_rays * block_samples * 40 bytes).
        block_samples: range samples per ray per iteration.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    sensor = sensor_pose(vehicle, options.mount_height_m)
    rot = sensor.rotation_matrix()
    origin = np.asarray(sensor.position, dtype=np.float64)

    elev = options.elevations_rad
    azim = options.azimuths_rad
    ce, se = np.cos(elev)[:, None], np.sin(elev)[:, None]
    local = np.stack(np.broadcast_arrays(ce * np.cos(azim)[None, :], ce * np.sin(azim)[None, :], se),
                     axis=-1).reshape(-1, 3)
    ring_of_ray = np.repeat(np.arange(len(elev), dtype=np.uint16), len(azim))
    dirs = local @ rot.T

    grid = scene.surface_grid
    bounds = r_start, r_end = _march_bounds(origin, dirs, grid.zmin, grid.zmax, scene.half_extent_m, options)
    todo = np.flatnonzero(r_end > r_start)

    hit_ray: list[np.ndarray] = []
    hit_lo: list[np.ndarray] = []
    hit_hi: list[np.ndarray] = []
    for c0 in range(0, len(todo), chunk_rays):
        ids, lo, hi = _march(origin, dirs, todo[c0 : c0 + chunk_rays], bounds, grid, options, block_samples)
        hit_ray.append(ids)
        hit_lo.append(lo)
        hit_hi.append(hi)
    ids = np.concatenate(hit_ray) if hit_ray else np.zeros(0, np.intp)
    lo = np.concatenate(hit_lo) if hit_lo else np.zeros(0)
    hi = np.concatenate(hit_hi) if hit_hi else np.zeros(0)

    rng_m = _refine(scene, origin, dirs[ids], lo, hi)
    rng_m = rng_m + rng.normal(0.0, options.range_noise_m, size=len(rng_m)) if options.range_noise_m else rng_m
    keep = (rng_m >= options.min_range_m) & (rng_m <= options.max_range_m)
    if options.dropout:
        keep &= rng.random(len(rng_m)) >= options.dropout
    ids, rng_m = ids[keep], rng_m[keep]
    xyz = origin + dirs[ids] * rng_m[:, None]

    canopy = np.asarray(scene.canopy(xyz[:, 0], xyz[:, 1]), dtype=np.float64)
    rough = canopy / options.roughness_full_height_m
    if options.roughness_noise:
        rough = rough + np.abs(rng.normal(0.0, options.roughness_noise, size=len(rough)))
    return Scan(xyz.astype(np.float32), np.clip(rough, 0.0, 1.0).astype(np.float32),
                ring_of_ray[ids], rng_m.astype(np.float32), (float(origin[0]), float(origin[1]),
                                                             float(origin[2])))


def _march_bounds(origin: np.ndarray, dirs: np.ndarray, zmin: float, zmax: float,
                  half_extent: float, options: LidarOptions) -> tuple[np.ndarray, np.ndarray]:
    """Per ray, the range interval where it can meet the surface."""
    ox, oy, oz = origin
    dx, dy, dz = dirs[:, 0], dirs[:, 1], dirs[:, 2]
    start = np.full(len(dirs), float(options.min_range_m))
    end = np.full(len(dirs), float(options.max_range_m))
    with np.errstate(divide="ignore", invalid="ignore"):
        # Above the highest surface: skip to where the ray comes down to it (or never).
        down = dz < 0
        if oz > zmax:
            start = np.where(down, np.maximum(start, (zmax - oz) / dz - options.march_step_m), np.inf)
        # Below the lowest surface the ray has surely hit: a step or two past it is enough.
        end = np.where(down, np.minimum(end, (zmin - oz) / dz + 2 * options.march_step_m), end)
        # Leave the scene's square: slab intersection in x and y.
        for o, d in ((ox, dx), (oy, dy)):
            t_exit = np.where(d > 0, (half_extent - o) / d, np.where(d < 0, (-half_extent - o) / d, np.inf))
            end = np.minimum(end, t_exit)
    return start, end


def _march(origin: np.ndarray, dirs: np.ndarray, ids: np.ndarray, bounds: tuple[np.ndarray, np.ndarray], grid,
           options: LidarOptions, block: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """March rays ``ids`` over their ``(start, end)`` ranges (:func:`_march_bounds`); return the
    rays that hit and their bracketing ranges (above, below)."""
    r_start, r_end = bounds
    step = np.float32(options.march_step_m)
    offs = (np.arange(block, dtype=np.float32) * step)[None, :]
    o = origin.astype(np.float32)
    inv = np.float32(1.0 / grid.resolution_m)
    values = grid.values
    rows, cols = values.shape
    ox_i = (o[0] - np.float32(grid.x0)) * inv
    oy_i = (o[1] - np.float32(grid.y0)) * inv
    d = dirs[ids].astype(np.float32)
    r0 = r_start[ids].astype(np.float32)
    r1 = r_end[ids].astype(np.float32)
    first_block = np.ones(len(ids), dtype=bool)
    active = np.arange(len(ids))
    out_ids, out_lo, out_hi = [], [], []
    while len(active):
        da = d[active]
        rs = r0[active, None] + offs  # (A, block)
        i = np.rint(ox_i + rs * (da[:, 0:1] * inv)).astype(np.intp)
        j = np.rint(oy_i + rs * (da[:, 1:2] * inv)).astype(np.intp)
        np.clip(i, 0, cols - 1, out=i)
        np.clip(j, 0, rows - 1, out=j)
        z = o[2] + rs * da[:, 2:3]
        below = (z < values[j, i]) & (rs <= r1[active, None])
        hit = below.any(axis=1)
        if hit.any():
            k = below[hit].argmax(axis=1)
            r_hi = rs[hit, k]
            r_lo = r_hi - step
            ha = active[hit]
            # A ray already under the surface at min range hit before it: no return. (A ray that
            # skipped down to the top of the scene starts a step above it, so it is never under.)
            lost = first_block[ha] & (k == 0) & (r0[ha] <= np.float32(options.min_range_m) + 1e-4)
            out_ids.append(ids[ha[~lost]])
            out_lo.append(r_lo[~lost])
            out_hi.append(r_hi[~lost])
        miss = active[~hit]
        r0[miss] += block * step
        first_block[miss] = False
        active = miss[r0[miss] <= r1[miss]]
    if not out_ids:
        return np.zeros(0, np.intp), np.zeros(0), np.zeros(0)
    return (np.concatenate(out_ids), np.concatenate(out_lo).astype(np.float64),
            np.concatenate(out_hi).astype(np.float64))


def _refine(scene: Scene, origin: np.ndarray, dirs: np.ndarray, lo: np.ndarray,
            hi: np.ndarray) -> np.ndarray:
    """Two secant steps on the exact surface between ranges ``lo`` (above) and ``hi`` (below)."""
    if len(lo) == 0:
        return lo

    def f(r: np.ndarray) -> np.ndarray:
        p = origin + dirs * r[:, None]
        return p[:, 2] - scene.surface(p[:, 0], p[:, 1])

    f_lo, f_hi = f(lo), f(hi)
    for it in range(2):
        denom = f_lo - f_hi
        ok = np.abs(denom) > 1e-12
        t = np.where(ok, f_lo / np.where(ok, denom, 1.0), 0.5)
        t = np.clip(t, 0.0, 1.0)
        r = lo + t * (hi - lo)
        if it == 1:
            return r
        f_r = f(r)
        above = f_r > 0
        lo, f_lo = np.where(above, r, lo), np.where(above, f_r, f_lo)
        hi, f_hi = np.where(above, hi, r), np.where(above, f_hi, f_r)
    return r  # pragma: no cover
