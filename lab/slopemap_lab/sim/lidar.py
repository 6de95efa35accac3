"""A spinning multi-ring LiDAR, ray-cast over a scene's surface with occlusion.

Every ray marches along range in fixed steps, all rays of a chunk at once (a ``(rays, samples)``
block per iteration; rays that hit drop out), against the scene's sampled surface grid. The first
sample below the surface brackets the hit with the sample before it; two secant steps on the exact
surface function then place the point. Rays start where they first dip below the highest surface
of the scene and stop where they leave the scene, pass the lowest surface, or reach
``max_range_m``, so upward rays over low terrain cost nothing.

Frames: the vehicle pose is on the ground (base frame, x forward, z up); the sensor's pose is the
vehicle's composed with the extrinsic (:attr:`LidarOptions.extrinsic`: ``mount_height_m`` up the
vehicle's z axis, pitched and rolled by ``mount_pitch_deg`` and ``mount_roll_deg``). Points come out
in the map frame (ENU), and in the sensor frame at the instant each was fired.

Besides the height field, a scene's crowns (:mod:`slopemap_lab.sim.crowns`) stop rays: each
ray's return is the nearer of its surface hit and its foliage stop. A revolution can take
``sweep_s`` (columns fire in turn, from the pose of their instant, as a real spinning sensor's
do) and a fraction of clouds carry wild points (absurd returns and multipath below the ground).
Every point says what it is (:data:`SURFACE`, :data:`CROWN`, :data:`WILD`) so the truth labels
can tell ground from not.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

from slopemap.core.pose import Pose, compose, quaternion_multiply, quaternion_to_matrix
from slopemap_lab.sim import crowns as crown_rays
from slopemap_lab.sim.scenes import Scene

#: What a point is (:attr:`Scan.kind`): the scene's surface (ground, vegetation, objects), foliage
#: of a crown, or a wild return.
SURFACE, CROWN, WILD = 0, 1, 2
#: A sweep's columns fire from one pose per block of about this many degrees of azimuth: the
#: vehicle moves under a millimetre and turns a few hundredths of a degree within a block.
SWEEP_BLOCK_DEG = 1.0
#: Wild point sorts, taken in turn: z = 1e6 in the sensor frame, range 1e4 along the ray, and a
#: multipath return this deep below the surface it came from (m, drawn uniformly).
WILD_Z_M = 1e6
WILD_RANGE_M = 1e4
MULTIPATH_DEPTH_M = (1.0, 5.0)


#: Rays marched together, and range samples per ray per iteration (memory about
#: CHUNK_RAYS * BLOCK_SAMPLES * 40 bytes).
CHUNK_RAYS = 16384
BLOCK_SAMPLES = 48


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
        mount_pitch_deg: the sensor pitched about the vehicle's y axis, deg; > 0 tilts its forward
            axis down (a tracked robot's sensor looking at the ground ahead, ~15-20 deg).
        mount_roll_deg: the sensor rolled about the vehicle's x axis, deg; > 0 lifts its left side.
        sweep_s: time one revolution takes, s: azimuth column k of n fires ``k / n * sweep_s``
            after the cloud's stamp, from the pose of that instant. 0: every column from the pose
            at the stamp.
        wild_cloud_fraction: fraction of clouds that carry wild points, in [0, 1].
        wild_points_per_cloud: wild points in such a cloud (returns replaced by absurd ones).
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
    mount_pitch_deg: float = 0.0
    mount_roll_deg: float = 0.0
    sweep_s: float = 0.0
    wild_cloud_fraction: float = 0.0
    wild_points_per_cloud: int = 4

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
        for name in ("mount_pitch_deg", "mount_roll_deg"):
            if not -90 < getattr(self, name) < 90:
                raise ValueError(f"{name} must be in (-90, 90) deg, got {getattr(self, name)!r}")
        if not 0 <= self.sweep_s <= 1.0:
            raise ValueError(f"sweep_s must be in [0, 1] s, got {self.sweep_s!r}")
        if not 0 <= self.wild_cloud_fraction <= 1:
            raise ValueError(f"wild_cloud_fraction must be in [0, 1], got {self.wild_cloud_fraction!r}")
        if not (isinstance(self.wild_points_per_cloud, int) and self.wild_points_per_cloud >= 0):
            raise ValueError(f"wild_points_per_cloud must be an integer >= 0, got {self.wild_points_per_cloud!r}")

    @property
    def extrinsic(self) -> Pose:
        """The sensor's pose in the vehicle frame (stamp 0): ``(0, 0, mount_height_m)``, rotated by
        ``Ry(pitch) Rx(roll)``. What a bag's /tf_static and ``input.clouds[].extrinsic`` carry."""
        p, r = math.radians(self.mount_pitch_deg), math.radians(self.mount_roll_deg)
        q = quaternion_multiply((0.0, math.sin(p / 2), 0.0, math.cos(p / 2)),
                                (math.sin(r / 2), 0.0, 0.0, math.cos(r / 2)))
        return Pose(0, (0.0, 0.0, float(self.mount_height_m)), q)

    @property
    def level(self) -> bool:
        """True when the sensor is mounted level (no pitch, no roll)."""
        return self.mount_pitch_deg == 0 and self.mount_roll_deg == 0

    def extrinsic_config(self) -> dict[str, list[float]]:
        """:attr:`extrinsic` as an ``input.clouds[].extrinsic`` table: ``translation`` (m) and
        ``rotation`` (quaternion x, y, z, w)."""
        e = self.extrinsic
        return {"translation": [float(v) for v in e.position], "rotation": [float(v) for v in e.orientation]}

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
        origin: the sensor position at the stamp, map frame, m.
        column: uint32 ``(N,)``, azimuth column (firing order, 0 = forward, counter-clockwise).
        time_offset_ns: int64 ``(N,)``, when the point was fired after the stamp, ns (0 without a sweep).
        kind: uint8 ``(N,)``, :data:`SURFACE`, :data:`CROWN` or :data:`WILD`.
        xyz_sensor: float32 ``(N, 3)``, the point in the sensor frame at its firing instant, m
            (what a driver publishes).
        intensity: float32 ``(N,)``, a return strength in [0, 255] (incidence on the surface,
            weak from foliage, weaker from wild returns).
    """

    xyz: np.ndarray
    roughness: np.ndarray
    ring: np.ndarray
    range_m: np.ndarray
    origin: tuple[float, float, float]
    column: np.ndarray | None = None
    time_offset_ns: np.ndarray | None = None
    kind: np.ndarray | None = None
    xyz_sensor: np.ndarray | None = None
    intensity: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.xyz)


def sensor_pose(vehicle: Pose, mount: float | LidarOptions) -> Pose:
    """The sensor's pose in the map frame: ``vehicle`` composed with the extrinsic of ``mount``
    (:class:`LidarOptions`), or, for a number, a level sensor ``mount`` m above ``vehicle`` along
    its z axis, same orientation."""
    if isinstance(mount, LidarOptions):
        if not mount.level:
            return compose(vehicle, mount.extrinsic)
        mount = mount.mount_height_m
    r = vehicle.rotation_matrix()
    p = np.asarray(vehicle.position, dtype=np.float64) + r[:, 2] * float(mount)
    return Pose(vehicle.stamp_ns, (float(p[0]), float(p[1]), float(p[2])), vehicle.orientation)


def to_frame(xyz_map: np.ndarray, pose: Pose) -> np.ndarray:
    """Map-frame points ``(N, 3)`` expressed in ``pose``'s frame (the inverse of
    :func:`slopemap.core.pose.transform_points`); float64."""
    r = quaternion_to_matrix(pose.orientation)
    return (np.asarray(xyz_map, dtype=np.float64) - np.asarray(pose.position)) @ r


def points_to_map(xyz_sensor: np.ndarray, time_offset_ns: np.ndarray, stamp_ns: int,
                  pose_at: Callable[[int], Pose], extrinsic: Pose) -> np.ndarray:
    """Sensor-frame points ``(N, 3)`` to the map frame, each from the vehicle pose at its own time
    (``pose_at(stamp_ns + time_offset_ns[i])`` composed with ``extrinsic``): a deskew. One pose per
    distinct time, vectorised over the points of each; float64 ``(N, 3)``."""
    xyz = np.asarray(xyz_sensor, dtype=np.float64)
    times, inverse = np.unique(np.asarray(time_offset_ns, dtype=np.int64), return_inverse=True)
    rot = np.empty((len(times), 3, 3))
    org = np.empty((len(times), 3))
    for k, t in enumerate(times):
        s = compose(pose_at(int(stamp_ns) + int(t)), extrinsic)
        rot[k], org[k] = s.rotation_matrix(), s.position
    inverse = inverse.reshape(-1)
    return np.einsum("nij,nj->ni", rot[inverse], xyz) + org[inverse]


def scan(scene: Scene, vehicle: Pose, options: LidarOptions = LidarOptions(),
         rng: np.random.Generator | None = None, *, pose_at: Callable[[int], Pose] | None = None,
         wild: bool | None = None) -> Scan:
    """Ray-cast one revolution from ``vehicle`` (base pose on the ground) over ``scene``.

    Args:
        scene: the terrain, and its crowns (``scene.crowns``) if it has any.
        vehicle: base pose at the cloud's stamp (the start of the sweep); the sensor is
            :func:`sensor_pose` of it.
        options: the sensor.
        rng: noise source (a fixed-seed generator when None, so scans are reproducible).
        pose_at: the vehicle's base pose at a stamp, ns (e.g. ``Drive.true_pose``): with
            ``options.sweep_s > 0``, each block of columns fires from its own instant's pose.
            None: the vehicle stands still at ``vehicle`` through the sweep.
        wild: whether this cloud carries wild points; None: drawn from ``rng`` with probability
            ``options.wild_cloud_fraction``.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    elev = options.elevations_rad
    azim = options.azimuths_rad
    n_az = len(azim)
    ce, se = np.cos(elev)[:, None], np.sin(elev)[:, None]
    local = np.stack(np.broadcast_arrays(ce * np.cos(azim)[None, :], ce * np.sin(azim)[None, :], se),
                     axis=-1).reshape(-1, 3)
    ring_of_ray = np.repeat(np.arange(len(elev), dtype=np.uint16), n_az)
    col_of_ray = np.tile(np.arange(n_az, dtype=np.uint32), len(elev))
    col_time_ns = np.rint(np.arange(n_az) / n_az * options.sweep_s * 1e9).astype(np.int64)

    sensor = sensor_pose(vehicle, options)
    origin = np.asarray(sensor.position, dtype=np.float64)
    if options.sweep_s > 0:
        rot_col, org_col = _sweep_poses(vehicle, options, col_time_ns, pose_at)
        dirs = np.einsum("rij,rj->ri", rot_col[col_of_ray], local)
        origins = org_col[col_of_ray]
    else:
        rot_col = sensor.rotation_matrix()[None]
        org_col = origin[None]
        dirs = local @ rot_col[0].T
        origins = np.broadcast_to(origin, dirs.shape)

    grid = scene.surface_grid
    bounds = r_start, r_end = _march_bounds(origins, dirs, grid.zmin, grid.zmax, scene.half_extent_m, options)
    todo = np.flatnonzero(r_end > r_start)

    hit_ray: list[np.ndarray] = []
    hit_lo: list[np.ndarray] = []
    hit_hi: list[np.ndarray] = []
    for c0 in range(0, len(todo), CHUNK_RAYS):
        ids, lo, hi = _march(origins, dirs, todo[c0 : c0 + CHUNK_RAYS], bounds, grid, options, BLOCK_SAMPLES)
        hit_ray.append(ids)
        hit_lo.append(lo)
        hit_hi.append(hi)
    ids = np.concatenate(hit_ray) if hit_ray else np.zeros(0, np.intp)
    lo = np.concatenate(hit_lo) if hit_lo else np.zeros(0)
    hi = np.concatenate(hit_hi) if hit_hi else np.zeros(0)

    rng_m = _refine(scene, origins[ids], dirs[ids], lo, hi)
    kind = np.full(len(ids), SURFACE, dtype=np.uint8)
    crowns = scene.crowns
    if len(crowns):
        exit_m = _exit_range(origins, dirs, scene.half_extent_m, options.max_range_m)
        ids, rng_m, kind = _through_crowns(origins, dirs, (ids, rng_m), crowns, n_az, exit_m, rng)
    rng_m = rng_m + rng.normal(0.0, options.range_noise_m, size=len(rng_m)) if options.range_noise_m else rng_m
    keep = (rng_m >= options.min_range_m) & (rng_m <= options.max_range_m)
    if options.dropout:
        keep &= rng.random(len(rng_m)) >= options.dropout
    ids, rng_m, kind = ids[keep], rng_m[keep], kind[keep]
    local_xyz = local[ids] * rng_m[:, None]
    xyz = origins[ids] + dirs[ids] * rng_m[:, None]

    if wild is None:
        wild = bool(options.wild_cloud_fraction) and rng.random() < options.wild_cloud_fraction
    if wild and options.wild_points_per_cloud and len(ids):
        pick = rng.choice(len(ids), size=min(len(ids), options.wild_points_per_cloud), replace=False)
        local_xyz[pick] = _wild_points(local[ids[pick]], rng_m[pick], dirs[ids[pick]], rng)
        rot = rot_col[col_of_ray[ids[pick]]] if len(rot_col) > 1 else np.broadcast_to(rot_col[0], (len(pick), 3, 3))
        xyz[pick] = np.einsum("nij,nj->ni", rot, local_xyz[pick]) + origins[ids[pick]]
        rng_m[pick] = np.linalg.norm(local_xyz[pick], axis=1)
        kind[pick] = WILD

    canopy = np.asarray(scene.canopy(xyz[:, 0], xyz[:, 1]), dtype=np.float64)
    rough = canopy / options.roughness_full_height_m
    if options.roughness_noise:
        rough = rough + np.abs(rng.normal(0.0, options.roughness_noise, size=len(rough)))
    rough[kind == CROWN] = 1.0  # foliage is as rough as it gets
    return Scan(xyz.astype(np.float32), np.clip(rough, 0.0, 1.0).astype(np.float32),
                ring_of_ray[ids], rng_m.astype(np.float32), (float(origin[0]), float(origin[1]),
                                                             float(origin[2])),
                column=col_of_ray[ids], time_offset_ns=col_time_ns[col_of_ray[ids]], kind=kind,
                xyz_sensor=local_xyz.astype(np.float32),
                intensity=_intensity(scene, xyz, dirs[ids], rng_m, kind))


def _sweep_poses(vehicle: Pose, options: LidarOptions, col_time_ns: np.ndarray,
                 pose_at: Callable[[int], Pose] | None) -> tuple[np.ndarray, np.ndarray]:
    """Per column, the sensor's rotation ``(n, 3, 3)`` and position ``(n, 3)``: one pose per block of
    :data:`SWEEP_BLOCK_DEG`, at the block's middle instant."""
    n = len(col_time_ns)
    per_block = max(1, int(round(SWEEP_BLOCK_DEG / (360.0 / n))))
    rot = np.empty((n, 3, 3))
    org = np.empty((n, 3))
    ext = options.extrinsic
    for c0 in range(0, n, per_block):
        c1 = min(n, c0 + per_block)
        t = int(round((col_time_ns[c0] + col_time_ns[c1 - 1]) / 2))
        base = vehicle if pose_at is None else pose_at(int(vehicle.stamp_ns) + t)
        s = compose(base, ext)
        rot[c0:c1], org[c0:c1] = s.rotation_matrix(), s.position
    return rot, org


def _through_crowns(origins: np.ndarray, dirs: np.ndarray, hits: tuple[np.ndarray, np.ndarray],
                    crowns: np.ndarray, n_az: int, exit_m: np.ndarray,
                    rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The surface hits ``(ids, rng_m)`` with foliage in front: each ray returns from the nearer of
    its surface hit and its crown stop (``exit_m``: where each ray leaves the scene, m). Rays with
    no surface hit can stop in a crown too; those come after the surface hits. Returns
    ``(ids, range_m, kind)``."""
    ids, rng_m = hits
    n = len(dirs)
    surf = np.full(n, np.inf)
    surf[ids] = rng_m
    reach = np.minimum(surf, exit_m)
    # Column-major order: a block of consecutive rays is a narrow fan the crowns are culled against.
    order = np.arange(n).reshape(-1, n_az).T.reshape(-1)
    stop = np.full(n, np.inf)
    stop[order] = crown_rays.first_stop(np.ascontiguousarray(origins[order]), dirs[order], reach[order],
                                        crowns, rng)
    in_crown = stop < surf
    kind = np.where(in_crown[ids], CROWN, SURFACE).astype(np.uint8)
    rng_m = np.where(in_crown[ids], stop[ids], rng_m)
    extra = np.flatnonzero(in_crown & ~np.isfinite(surf))
    return (np.concatenate([ids, extra]), np.concatenate([rng_m, stop[extra]]),
            np.concatenate([kind, np.full(len(extra), CROWN, np.uint8)]))


def _exit_range(origins: np.ndarray, dirs: np.ndarray, half_extent: float, max_range_m: float) -> np.ndarray:
    """Range at which each ray leaves the scene's square (or ``max_range_m``), m."""
    end = np.full(len(dirs), float(max_range_m))
    with np.errstate(divide="ignore", invalid="ignore"):
        for axis in (0, 1):
            o, d = origins[:, axis], dirs[:, axis]
            t_exit = np.where(d > 0, (half_extent - o) / d, np.where(d < 0, (-half_extent - o) / d, np.inf))
            end = np.minimum(end, t_exit)
    return end


def _wild_points(local_dirs: np.ndarray, range_m: np.ndarray, dirs_map: np.ndarray,
                 rng: np.random.Generator) -> np.ndarray:
    """Sensor-frame wild returns for rays with true ranges ``range_m``: in turn, z = 1e6, range 1e4
    along the ray, and multipath (the ray's return pushed on along it until it lies
    :data:`MULTIPATH_DEPTH_M` below its true point; a ray that does not go down is pushed 10 m on)."""
    n = len(range_m)
    sort = np.arange(n) % 3
    out = local_dirs * range_m[:, None]
    out[sort == 0, 2] = WILD_Z_M
    out[sort == 1] = local_dirs[sort == 1] * WILD_RANGE_M
    multi = sort == 2
    depth = rng.uniform(*MULTIPATH_DEPTH_M, size=int(multi.sum()))
    down = -dirs_map[multi, 2]
    extra = np.where(down > 0.05, depth / np.maximum(down, 0.05), 10.0)
    out[multi] = local_dirs[multi] * (range_m[multi] + extra)[:, None]
    return out


def _intensity(scene: Scene, xyz: np.ndarray, dirs: np.ndarray, range_m: np.ndarray, kind: np.ndarray) -> np.ndarray:
    """float32 ``(N,)`` in [0, 255]: surface returns by the cosine of their incidence on the sampled
    surface (no falloff with range: drivers report calibrated reflectivity-like values), foliage
    weak, wild returns weaker still."""
    grid = scene.surface_grid
    h = grid.resolution_m
    x, y = xyz[:, 0], xyz[:, 1]
    with np.errstate(invalid="ignore"):
        gx = (grid.lookup(x + h, y) - grid.lookup(x - h, y)) / (2 * h)
        gy = (grid.lookup(x, y + h) - grid.lookup(x, y - h)) / (2 * h)
    # Off the sampled grid (wild points, the scene's edge) the lookup reads -inf: take it as level.
    gx = np.where(np.isfinite(gx), gx, 0.0)
    gy = np.where(np.isfinite(gy), gy, 0.0)
    normal = np.stack([-gx, -gy, np.ones_like(gx)], axis=1)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    out = 20.0 + 200.0 * np.abs(np.einsum("ij,ij->i", normal, dirs))
    out = np.where(kind == CROWN, 40.0, out)
    out = np.where(kind == WILD, 5.0, out)
    return out.astype(np.float32)


def _march_bounds(origins: np.ndarray, dirs: np.ndarray, zmin: float, zmax: float,
                  half_extent: float, options: LidarOptions) -> tuple[np.ndarray, np.ndarray]:
    """Per ray (origins ``(N, 3)``, one per ray), the range interval where it can meet the surface."""
    ox, oy, oz = origins[:, 0], origins[:, 1], origins[:, 2]
    dx, dy, dz = dirs[:, 0], dirs[:, 1], dirs[:, 2]
    start = np.full(len(dirs), float(options.min_range_m))
    end = np.full(len(dirs), float(options.max_range_m))
    with np.errstate(divide="ignore", invalid="ignore"):
        # Above the highest surface: skip to where the ray comes down to it (or never).
        down = dz < 0
        above = oz > zmax
        start = np.where(above, np.where(down, np.maximum(start, (zmax - oz) / dz - options.march_step_m), np.inf),
                         start)
        # Below the lowest surface the ray has surely hit: a step or two past it is enough.
        end = np.where(down, np.minimum(end, (zmin - oz) / dz + 2 * options.march_step_m), end)
        # Leave the scene's square: slab intersection in x and y.
        for o, d in ((ox, dx), (oy, dy)):
            t_exit = np.where(d > 0, (half_extent - o) / d, np.where(d < 0, (-half_extent - o) / d, np.inf))
            end = np.minimum(end, t_exit)
    return start, end


def _march(origins: np.ndarray, dirs: np.ndarray, ids: np.ndarray, bounds: tuple[np.ndarray, np.ndarray], grid,
           options: LidarOptions, block: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """March rays ``ids`` (from ``origins[ids]``) over their ``(start, end)`` ranges
    (:func:`_march_bounds`); return the rays that hit and their bracketing ranges (above, below)."""
    r_start, r_end = bounds
    step = np.float32(options.march_step_m)
    offs = (np.arange(block, dtype=np.float32) * step)[None, :]
    o = origins[ids].astype(np.float32)
    inv = np.float32(1.0 / grid.resolution_m)
    values = grid.values
    rows, cols = values.shape
    ox_i = (o[:, 0:1] - np.float32(grid.x0)) * inv
    oy_i = (o[:, 1:2] - np.float32(grid.y0)) * inv
    oz = o[:, 2:3]
    d = dirs[ids].astype(np.float32)
    r0 = r_start[ids].astype(np.float32)
    r1 = r_end[ids].astype(np.float32)
    first_block = np.ones(len(ids), dtype=bool)
    active = np.arange(len(ids))
    out_ids, out_lo, out_hi = [], [], []
    while len(active):
        da = d[active]
        rs = r0[active, None] + offs  # (A, block)
        i = np.rint(ox_i[active] + rs * (da[:, 0:1] * inv)).astype(np.intp)
        j = np.rint(oy_i[active] + rs * (da[:, 1:2] * inv)).astype(np.intp)
        np.clip(i, 0, cols - 1, out=i)
        np.clip(j, 0, rows - 1, out=j)
        z = oz[active] + rs * da[:, 2:3]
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


def _refine(scene: Scene, origins: np.ndarray, dirs: np.ndarray, lo: np.ndarray,
            hi: np.ndarray) -> np.ndarray:
    """Two secant steps on the exact surface between ranges ``lo`` (above) and ``hi`` (below), for
    rays from ``origins`` (``(N, 3)`` or ``(3,)``) along ``dirs``."""
    if len(lo) == 0:
        return lo

    def f(r: np.ndarray) -> np.ndarray:
        p = origins + dirs * r[:, None]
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
