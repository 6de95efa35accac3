"""Non-ground objects in a scene, and raw clouds with per-point truth labels.

The simulator is 2.5-D: the LiDAR hits a height field, ``Scene.surface(x, y)``. Objects are
height fields above the true ground: parked vehicles and walls are boxes, poles and tree trunks
are cylinders (their crowns, which overhang, a height field cannot hold). Their sides rise over
``EDGE_M`` (one sample of the ray-cast grid), near vertical, so the ray cast's exact refinement
resolves them. An :class:`ObjectScene` is a :class:`~slopemap_lab.sim.scenes.Scene` whose surface
stands the objects on the ground (an object in grass rises from the ground, not from the grass);
its ``ground``, and so its ``truth``, stay the bare ground.

A raw point's truth label: it is ground when it is a surface return (not foliage of a crown, not a
wild return: :attr:`~slopemap_lab.sim.lidar.Scan.kind`) that lies on the scene's surface without
objects (ground plus leaked vegetation, what a ground cloud holds) to within ``GROUND_TOL_M``; any
other point lies on an object, in a crown, or is wild.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterator
from typing import NamedTuple

import numpy as np

from slopemap.core.pose import Pose
from slopemap_lab.sim.crowns import check_crowns, crown
from slopemap_lab.sim.drive import Drive
from slopemap_lab.sim.lidar import SURFACE, LidarOptions, Scan, scan
from slopemap_lab.sim.scenes import Scene, _polyline_distance, berms, smoothstep, street

#: Horizontal width over which an object's side rises, m.
EDGE_M = 0.05
#: A point this close to the object-free surface, m, is ground: range noise (2 cm along the ray)
#: on a steep berm face moves a ground point up to about 5 cm off it.
GROUND_TOL_M = 0.1


@dataclasses.dataclass(frozen=True, eq=False)
class ObjectSet:
    """Boxes and upright cylinders standing on the ground.

    Attributes:
        boxes: float64 ``(B, 6)``: centre x, centre y (m), length along the yaw, width (m),
            height above the ground (m), yaw (rad, ENU from +x).
        cylinders: float64 ``(C, 4)``: centre x, centre y, radius, height above the ground, m.
        crowns: float64 ``(K, 6)``: porous ellipsoids that overhang, not part of the height field
            (:mod:`slopemap_lab.sim.crowns`: x, y, absolute z_centre, radius_h, radius_v, m,
            density, 1/m).
    """

    boxes: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 6)))
    cylinders: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 4)))
    crowns: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 6)))

    def __post_init__(self) -> None:
        object.__setattr__(self, "crowns", check_crowns(self.crowns))
        for name, cols in (("boxes", 6), ("cylinders", 4)):
            a = np.asarray(getattr(self, name), dtype=np.float64)
            if a.size == 0:
                a = np.zeros((0, cols))
            if a.ndim != 2 or a.shape[1] != cols:
                raise ValueError(f"{name} must be an array of shape (n, {cols}), got shape {a.shape}")
            if not np.isfinite(a).all():
                raise ValueError(f"{name} must be finite, got {a!r}")
            sizes = a[:, 2:5] if name == "boxes" else a[:, 2:4]
            if (sizes <= 0).any():
                raise ValueError(f"every size and height of {name} must be > 0 m, got {sizes!r}")
            object.__setattr__(self, name, a)

    def __len__(self) -> int:
        return len(self.boxes) + len(self.cylinders) + len(self.crowns)

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Height of the tallest object above the ground at ``(x, y)``, m, 0 off every object;
        vectorised and broadcasting (a loop over the few objects, not the points). Crowns are not
        part of it: they overhang. On a lattice (``x`` ascending ``(1, n)``, ``y`` ascending
        ``(m, 1)``, as a surface grid samples it) each object is evaluated on its own bounding
        window only, so a forest of trunks costs no more than a few."""
        xa, ya = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        if (xa.ndim == 2 and ya.ndim == 2 and xa.shape[0] == 1 and ya.shape[1] == 1 and xa.shape[1] > 1
                and ya.shape[0] > 1 and (np.diff(xa[0]) > 0).all() and (np.diff(ya[:, 0]) > 0).all()):
            return self._height_lattice(xa[0], ya[:, 0])
        x, y = np.broadcast_arrays(xa, ya)
        if len(self.boxes) + len(self.cylinders) > 8 and x.size > 4096:
            return self._height_bucketed(x.reshape(-1), y.reshape(-1)).reshape(x.shape)
        h = np.zeros(x.shape)
        for row in self.boxes:
            h = np.maximum(h, _box_height(row, x, y))
        for row in self.cylinders:
            h = np.maximum(h, _cylinder_height(row, x, y))
        return h

    def _rows(self) -> list[tuple[np.ndarray, Callable, float]]:
        """``(row, height function, reach)`` of every box and cylinder; reach: how far from its centre
        it rises, m."""
        rows = [(r, _box_height, math.hypot(r[2], r[3]) / 2 + EDGE_M) for r in self.boxes]
        return rows + [(r, _cylinder_height, r[2] + EDGE_M) for r in self.cylinders]

    def _height_bucketed(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """:meth:`height` of scattered points ``(N,)``: the points sorted into square buckets once, each
        object evaluated on the buckets under it only (a ray cast's hits, among many trunks)."""
        h = np.zeros(x.shape)
        finite = np.isfinite(x) & np.isfinite(y)
        if not finite.any():
            return h
        size = 2.0
        x0, y0 = float(x[finite].min()), float(y[finite].min())
        ny = int((float(y[finite].max()) - y0) // size) + 1
        bx = np.where(finite, (x - x0) // size, -1).astype(np.int64)
        by = np.where(finite, (y - y0) // size, 0).astype(np.int64)
        key = np.where(finite, bx * ny + by, -1)
        order = np.argsort(key, kind="stable")
        keys = key[order]
        for row, fn, reach in self._rows():
            c0, c1 = int((row[0] - reach - x0) // size), int((row[0] + reach - x0) // size)
            r0, r1 = max(0, int((row[1] - reach - y0) // size)), min(ny - 1, int((row[1] + reach - y0) // size))
            if r1 < r0:
                continue
            for c in range(max(0, c0), c1 + 1):
                lo, hi = np.searchsorted(keys, [c * ny + r0, c * ny + r1 + 1])
                if hi > lo:
                    idx = order[lo:hi]
                    h[idx] = np.maximum(h[idx], fn(row, x[idx], y[idx]))
        return h

    def _height_lattice(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        h = np.zeros((len(ys), len(xs)))
        for row, fn, reach in self._rows():
            i0, i1 = np.searchsorted(xs, [row[0] - reach, row[0] + reach])
            j0, j1 = np.searchsorted(ys, [row[1] - reach, row[1] + reach])
            if i1 > i0 and j1 > j0:
                sub = h[j0:j1, i0:i1]
                np.maximum(sub, fn(row, xs[None, i0:i1], ys[j0:j1, None]), out=sub)
        return h


def _box_height(row: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    cx, cy, length, width, height, yaw = row
    c, s = math.cos(yaw), math.sin(yaw)
    u = (x - cx) * c + (y - cy) * s
    v = -(x - cx) * s + (y - cy) * c
    inside = (np.clip((length / 2 - np.abs(u)) / EDGE_M + 0.5, 0.0, 1.0)
              * np.clip((width / 2 - np.abs(v)) / EDGE_M + 0.5, 0.0, 1.0))
    return height * inside


def _cylinder_height(row: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    cx, cy, radius, height = row
    return height * np.clip((radius - np.hypot(x - cx, y - cy)) / EDGE_M + 0.5, 0.0, 1.0)


def vehicle(x: float, y: float, yaw_deg: float = 0.0) -> tuple[float, ...]:
    """A parked car: a box 4.5 m x 1.8 m, 1.5 m high (a row of :attr:`ObjectSet.boxes`)."""
    return (x, y, 4.5, 1.8, 1.5, math.radians(yaw_deg))


def wall(x: float, y: float, yaw_deg: float = 0.0, length_m: float = 10.0) -> tuple[float, ...]:
    """A wall 0.3 m thick and 2 m high, ``length_m`` long along ``yaw_deg``."""
    return (x, y, length_m, 0.3, 2.0, math.radians(yaw_deg))


def pole(x: float, y: float) -> tuple[float, ...]:
    """A pole 0.2 m across and 4 m high (a row of :attr:`ObjectSet.cylinders`)."""
    return (x, y, 0.1, 4.0)


def trunk(x: float, y: float) -> tuple[float, ...]:
    """A tree trunk 0.4 m across and 3 m high."""
    return (x, y, 0.2, 3.0)


@dataclasses.dataclass(frozen=True, eq=False)
class ObjectScene(Scene):
    """A scene with objects standing on its ground.

    Attributes (besides :class:`~slopemap_lab.sim.scenes.Scene`'s):
        objects: what stands on the ground.
    """

    objects: ObjectSet = dataclasses.field(default_factory=ObjectSet)

    @property
    def crowns(self) -> np.ndarray:
        """The objects' crowns, float64 ``(K, 6)``."""
        return self.objects.crowns

    def base_surface(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The surface without the objects (ground plus leaked vegetation), m."""
        return super().surface(x, y)

    def surface(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """What the LiDAR hits: the objects on the ground where they rise above the vegetation, m."""
        base = self.base_surface(x, y)
        if not len(self.objects):
            return base
        return np.maximum(base, self.ground(x, y) + self.objects.height(x, y))

    def is_ground_point(self, xyz_map: np.ndarray, tol_m: float = GROUND_TOL_M) -> np.ndarray:
        """bool ``(N,)``: True for points (float ``(N, 3)``, map frame, m) on the object-free surface."""
        xyz = np.asarray(xyz_map, dtype=np.float64)
        return xyz[:, 2] - self.base_surface(xyz[:, 0], xyz[:, 1]) <= tol_m

    def object_footprint(self, origin_ix: int, origin_iy: int, shape: tuple[int, int],
                         resolution_m: float, min_height_m: float = 0.3, *, touching: bool = False) -> np.ndarray:
        """bool ``(rows, cols)`` on a map window's lattice (as :meth:`Scene.truth`): cells whose
        centre has an object at least ``min_height_m`` tall; with ``touching``, cells any part of
        such an object falls in (sampled at nine points of the cell: a pole thinner than a cell
        misses every centre)."""
        rows, cols = shape
        at = (0.05, 0.5, 0.95) if touching else (0.5,)
        out = np.zeros((rows, cols), dtype=bool)
        for fx in at:
            x = ((origin_ix + np.arange(cols) + fx) * resolution_m)[None, :]
            for fy in at:
                y = ((origin_iy + np.arange(rows) + fy) * resolution_m)[:, None]
                out |= self.objects.height(x, y) >= min_height_m
        return out


def with_objects(scene: Scene, objects: ObjectSet, *, name: str | None = None,
                 description: str | None = None) -> ObjectScene:
    """A new :class:`ObjectScene`: ``scene`` (its ground, vegetation, path, extent) with ``objects``."""
    fields = {f.name: getattr(scene, f.name) for f in dataclasses.fields(Scene)}
    if name is not None:
        fields["name"] = name
    if description is not None:
        fields["description"] = description
    return ObjectScene(**fields, objects=objects)


class RawScan(NamedTuple):
    """A raw revolution: the scan (all points, objects too) and each point's truth label."""

    scan: Scan
    is_ground: np.ndarray  # bool (N,), True on the object-free surface


def raw_scan(scene: Scene, vehicle_pose: Pose, options: LidarOptions = LidarOptions(),
             rng: np.random.Generator | None = None, **scan_kwargs) -> RawScan:
    """:func:`~slopemap_lab.sim.lidar.scan` of ``scene`` with the truth labels (all surface points
    ground for a scene without objects). Points on objects carry roughness as every point does
    (the canopy under them). ``scan_kwargs`` go to ``scan`` (``pose_at``, ``wild``)."""
    s = scan(scene, vehicle_pose, options, rng, **scan_kwargs)
    return RawScan(s, truth_labels(scene, s.xyz, s.kind))


class RawFrame(NamedTuple):
    """One raw revolution of a drive: as :class:`~slopemap_lab.sim.drive.Frame` (``xyz`` float32
    ``(N, 3)`` map frame, each point from the true pose of its firing instant; ``pose`` the
    reported one at the stamp), plus ``true_pose`` (at the stamp) and ``is_ground`` (bool ``(N,)``),
    and what a driver would publish: ``xyz_sensor`` (float32 ``(N, 3)``, the sensor frame at each
    point's instant), ``time_offset_ns`` (int64 ``(N,)`` after the stamp; all 0 without a
    sweep), ``ring`` (uint16), ``intensity`` (float32) and ``kind`` (uint8,
    :data:`~slopemap_lab.sim.lidar.SURFACE` / ``CROWN`` / ``WILD``)."""

    stamp_ns: int
    pose: Pose
    true_pose: Pose
    xyz: np.ndarray
    roughness: np.ndarray
    is_ground: np.ndarray
    xyz_sensor: np.ndarray | None = None
    time_offset_ns: np.ndarray | None = None
    ring: np.ndarray | None = None
    intensity: np.ndarray | None = None
    kind: np.ndarray | None = None


def raw_frames(drive: Drive, seconds: float | None = None) -> Iterator[RawFrame]:
    """The drive's clouds, every point kept, each labelled ground or not."""
    for stamp, s in drive.scans(seconds):
        yield RawFrame(stamp, drive.reported_pose(stamp), drive.true_pose(stamp), s.xyz, s.roughness,
                       truth_labels(drive.scene, s.xyz, s.kind), s.xyz_sensor, s.time_offset_ns, s.ring,
                       s.intensity, s.kind)


def truth_labels(scene: Scene, xyz: np.ndarray, kind: np.ndarray | None = None) -> np.ndarray:
    """bool ``(N,)``: True for ground points of ``xyz`` (float ``(N, 3)``, map frame): surface returns
    (``kind``, uint8 ``(N,)``; None: all surface) on the object-free surface."""
    surface = np.ones(len(xyz), dtype=bool) if kind is None else np.asarray(kind) == SURFACE
    if isinstance(scene, ObjectScene):
        return surface & scene.is_ground_point(xyz)
    return surface


# ---------------------------------------------------------------------------------------------
# Scenes with objects


def street_objects() -> ObjectScene:
    """The street (Test 1) with three cars parked in the north lane, one on the south verge, four
    poles on the north verge and a 10 m wall on the lawn; the path (south lane) passes them all."""
    objects = ObjectSet(
        boxes=np.array([vehicle(-12.0, 2.0), vehicle(0.0, 2.0), vehicle(11.0, 2.2, 3.0),
                        vehicle(5.0, -5.5), wall(0.0, 9.0)]),
        cylinders=np.array([pole(-15.0, 5.5), pole(-5.0, 5.5), pole(5.0, 5.5), pole(15.0, 5.5)]))
    return with_objects(street(), objects, name="street_objects",
                        description="the street with parked cars, poles and a wall")


def berms_trees() -> ObjectScene:
    """The berms (Test 3) with tree trunks in the clearing and on the flat beyond the berms,
    off the path (y = 0, through the gaps)."""
    objects = ObjectSet(cylinders=np.array([
        trunk(-4.0, 4.5), trunk(3.0, -5.0), trunk(5.5, 5.0), trunk(-5.5, -4.5), trunk(0.0, 6.0),
        trunk(-21.0, 6.0), trunk(21.0, -7.0), trunk(22.0, 9.0), trunk(-20.0, -10.0)]))
    return with_objects(berms(), objects, name="berms_trees",
                        description="berms round a clearing under vegetation, with tree trunks")


#: The forest floor's grade: a tilt of this many degrees (its mean) and rolling waves that add up to
#: at most ``FOREST_ROLL`` of grade, so the floor's slope stays within 5-20 deg everywhere.
FOREST_TILT_DEG = 12.5
FOREST_ROLL = 0.13


def forest(seed: int = 11) -> ObjectScene:
    """A forest on a hillside: a rolling floor sloping 5-20 deg everywhere (a 12.5 deg tilt and two
    long waves, analytic), about 150 trees (trunks 0.2-0.5 m across up into porous crowns whose
    bottoms are 3-7 m and tops up to 15 m above the floor), 40 porous bushes about a metre high
    and patchy undergrowth (0.1-0.4 m, half of it in the ground cloud); a 50 m track winds
    through, clear of trunks and bushes by 1.5 m, under the crowns. Seeded: the same seed, the same
    forest."""
    rng = np.random.default_rng(seed)
    half = 40.0
    path = ((-24.0, -6.0), (-8.0, 0.0), (8.0, -3.0), (24.0, 4.0))
    tilt = math.tan(math.radians(FOREST_TILT_DEG))
    tilt_dir = rng.uniform(0.0, 2 * math.pi)
    gx0, gy0 = tilt * math.cos(tilt_dir), tilt * math.sin(tilt_dir)
    # Each wave's grade amplitude is A * k; together at most FOREST_ROLL, so |grad| is the tilt +- that.
    waves = []
    for _ in range(2):
        wavelength = rng.uniform(18.0, 35.0)
        k = 2 * math.pi / wavelength
        heading = tilt_dir + rng.uniform(-0.35, 0.35)  # near the fall line: steps of steeper and gentler floor
        waves.append((FOREST_ROLL / 2 / k, k * math.cos(heading), k * math.sin(heading), rng.uniform(0, 2 * math.pi)))

    def ground(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        z = gx0 * x + gy0 * y
        for amp, kx, ky, phase in waves:
            z = z + amp * np.sin(kx * x + ky * y + phase)
        return z

    tuft = rng.uniform(0, 2 * math.pi, size=3)

    def canopy(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        # Patchy undergrowth, off the track.
        t = np.sin(0.55 * x + tuft[0]) * np.sin(0.47 * y + tuft[1]) + np.sin(0.21 * x - 0.33 * y + tuft[2])
        patches = 0.1 + 0.3 * smoothstep(t - 0.9, 0.8)
        clear = smoothstep(_polyline_distance(x, y, path) - 1.5, 1.0)
        return np.where(t > 0.5, patches, 0.0) * clear

    trees = _spread(rng, 150, half - 3.0, path, clearance_m=2.0, spacing_m=3.5)
    trunk_r = rng.uniform(0.1, 0.25, len(trees))
    bottom = rng.uniform(3.0, 7.0, len(trees))
    top = np.minimum(15.0, bottom + rng.uniform(4.0, 9.0, len(trees)))
    radius = rng.uniform(1.5, 3.5, len(trees))
    density = rng.uniform(0.6, 2.0, len(trees))
    g_tree = ground(trees[:, 0], trees[:, 1])
    # A trunk goes on up inside its crown to the crown's middle: rays through the foliage meet it.
    cylinders = np.column_stack([trees, trunk_r, (bottom + top) / 2])
    crowns = np.array([crown(x, y, b, t, r, d, ground_m=g)
                       for (x, y), b, t, r, d, g in zip(trees, bottom, top, radius, density, g_tree)])
    bushes = _spread(rng, 40, half - 3.0, path, clearance_m=2.7, spacing_m=2.0, avoid=(trees, 1.5))
    b_r = rng.uniform(0.6, 1.2, len(bushes))
    b_v = rng.uniform(0.4, 0.7, len(bushes))
    g_bush = ground(bushes[:, 0], bushes[:, 1])
    bush_rows = np.column_stack([bushes, g_bush + b_v - 0.1, b_r, b_v, rng.uniform(2.0, 4.0, len(bushes))])
    objects = ObjectSet(cylinders=cylinders, crowns=np.concatenate([crowns, bush_rows]))
    return ObjectScene("forest", ground, canopy, path, leak=0.5, half_extent_m=half, objects=objects,
                       description="a forest on a 5-20 deg rolling hillside: trunks, porous crowns 3-15 m up, "
                                   "bushes and undergrowth")


def _spread(rng: np.random.Generator, count: int, half_m: float, path: tuple[tuple[float, float], ...], *,
            clearance_m: float, spacing_m: float, avoid: tuple[np.ndarray, float] | None = None) -> np.ndarray:
    """Up to ``count`` points ``(n, 2)`` in the square of half side ``half_m``, at least ``clearance_m``
    from the path, ``spacing_m`` from each other and, with ``avoid = (points, avoid_m)``, ``avoid_m``
    from those points: uniform candidates,
    thinned in order (a loop over the few accepted points, not over map cells)."""
    cand = rng.uniform(-half_m, half_m, size=(count * 20, 2))
    cand = cand[_polyline_distance(cand[:, 0], cand[:, 1], path) >= clearance_m]
    if avoid is not None and len(avoid[0]):
        points, avoid_m = avoid
        d = np.hypot(cand[:, None, 0] - points[None, :, 0], cand[:, None, 1] - points[None, :, 1]).min(axis=1)
        cand = cand[d >= avoid_m]
    taken = np.zeros((0, 2))
    for p in cand:
        if len(taken) == count:
            break
        if not len(taken) or np.min(np.hypot(*(taken - p).T)) >= spacing_m:
            taken = np.vstack([taken, p])
    return taken


#: Scene name -> factory of the scenes with objects.
OBJECT_SCENES: dict[str, Callable[[], ObjectScene]] = {
    "street_objects": street_objects,
    "berms_trees": berms_trees,
    "forest": forest,
}


def get_object_scene(name: str) -> ObjectScene:
    """The scene with objects registered as ``name``; ``ValueError`` naming the choices otherwise."""
    try:
        return OBJECT_SCENES[name]()
    except KeyError:
        raise ValueError(f"unknown scene with objects {name!r}; choose one of {', '.join(OBJECT_SCENES)}") from None
