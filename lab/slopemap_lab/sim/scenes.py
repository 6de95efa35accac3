"""Synthetic terrain scenes after the paper's section 4 tests, with ground truth on any lattice.

A :class:`Scene` is a true ground height field ``ground(x, y)`` (m), a vegetation height field
``canopy(x, y)`` (canopy height above the ground, m, 0 where there is none) and a vehicle path.
Both fields are vectorised functions of map-frame (ENU) coordinates, defined everywhere; the
LiDAR only sees them inside ``[-half_extent_m, half_extent_m]^2``, through a grid sampled at
``grid_resolution_m``.

Dense vegetation leaks into the ground cloud at canopy height, as an imperfect ground
segmentation does: the LiDAR sees ``ground + leak * canopy``. The truth is always the bare
ground: vegetation of increasing height makes a false slope, never a true one.

Every scene is kept in this one file, a little over 400 lines: each is a few dozen lines of terrain
built from the shared profile helpers, and a reader compares them side by side.

Real lethal features are several metres wide (wider than a 1.5 m morphology kernel) and rounded,
so a 0.3 m lattice can map them. Curbs rise over a metre (a mountable curb) and stay below the
lethal threshold, as the paper's street map shows them ("traversable grade").
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable

import numpy as np

from slopemap.core.params import LethalParams

HeightFn = Callable[[np.ndarray, np.ndarray], np.ndarray]

#: Canopy heights below this count as bare ground in the truth's ``vegetation`` layer, m.
VEGETATION_MIN_M = 0.02


@dataclasses.dataclass(frozen=True)
class SurfaceGrid:
    """A height field sampled on a square grid: ``values[j, i]`` at ``(x0 + i*res, y0 + j*res)``.

    Attributes:
        values: float32 ``(n, n)``, m, row = y.
        x0, y0: coordinates of sample ``[0, 0]``, m.
        resolution_m: sample spacing, m.
    """

    values: np.ndarray
    x0: float
    y0: float
    resolution_m: float

    @property
    def zmin(self) -> float:
        return float(self.values.min())

    @property
    def zmax(self) -> float:
        return float(self.values.max())

    def lookup(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Nearest-sample height at ``(x, y)``; points outside the grid read ``-inf``."""
        inv = 1.0 / self.resolution_m
        i = np.rint((x - self.x0) * inv).astype(np.intp)
        j = np.rint((y - self.y0) * inv).astype(np.intp)
        rows, cols = self.values.shape
        inside = (i >= 0) & (i < cols) & (j >= 0) & (j < rows)
        out = np.full(np.shape(x), -np.inf, dtype=np.float32)
        out[inside] = self.values[j[inside], i[inside]]
        return out


@dataclasses.dataclass(frozen=True, eq=False)
class Scene:
    """One synthetic test scene.

    Attributes:
        name: registry name.
        ground: true ground height ``z = ground(x, y)``, m, vectorised and broadcasting.
        canopy: vegetation height above the ground, m, 0 where none.
        path: the vehicle's waypoints ``((x, y), ...)``, m, driven in order.
        leak: fraction of the canopy height that ends up in the ground cloud (1: dense vegetation,
            the segmentation keeps the canopy top as ground; 0: the LiDAR sees the ground).
        half_extent_m: the LiDAR sees the scene inside ``[-half_extent_m, half_extent_m]^2``.
        grid_resolution_m: spacing of the sampled surface the LiDAR ray-casts against, m.
        description: one line, for reports.
    """

    name: str
    ground: HeightFn
    canopy: HeightFn
    path: tuple[tuple[float, float], ...]
    leak: float = 1.0
    half_extent_m: float = 40.0
    grid_resolution_m: float = 0.05
    description: str = ""

    def __post_init__(self) -> None:
        if len(self.path) < 2:
            raise ValueError(f"path must have at least 2 waypoints, got {len(self.path)}")
        if not 0.0 <= self.leak <= 1.0:
            raise ValueError(f"leak must be in [0, 1], got {self.leak!r}")
        if not self.half_extent_m > 0:
            raise ValueError(f"half_extent_m must be > 0, got {self.half_extent_m!r}")
        if not 0 < self.grid_resolution_m <= 1.0:
            raise ValueError(f"grid_resolution_m must be in (0, 1] m, got {self.grid_resolution_m!r}")

    @property
    def crowns(self) -> np.ndarray:
        """Porous crowns over the surface, float64 ``(K, 6)`` (:mod:`slopemap_lab.sim.crowns`);
        a height-field scene has none."""
        return np.zeros((0, 6))

    def surface(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """What the LiDAR hits: ground plus the leaked part of the canopy, m."""
        return self.ground(x, y) + self.leak * self.canopy(x, y)

    @functools.cached_property
    def surface_grid(self) -> SurfaceGrid:
        """:meth:`surface` sampled over the extent (computed once, row chunks)."""
        res = self.grid_resolution_m
        n = int(round(2 * self.half_extent_m / res)) + 1
        x0 = y0 = -self.half_extent_m
        xs = x0 + res * np.arange(n)
        values = np.empty((n, n), dtype=np.float32)
        step = max(1, 400_000 // n)
        for j in range(0, n, step):
            ys = (y0 + res * np.arange(j, min(n, j + step)))[:, None]
            values[j : j + step] = self.surface(xs[None, :], ys)
        return SurfaceGrid(values, x0, y0, res)

    def truth(self, origin_ix: int, origin_iy: int, shape: tuple[int, int], resolution_m: float,
              lethal_slope_deg: float = LethalParams.lethal_slope_deg) -> dict[str, np.ndarray]:
        """Ground-truth layers on the lattice of a map window.

        Cell ``[row, col]`` covers ``[(origin_ix + col) r, +r) x [(origin_iy + row) r, +r)``. The
        gradient is the central difference of the true ground across the cell (its mean over
        the cell's span in each axis), so a plane reads exactly and a step reads as the grade
        a 0.3 m map can resolve.

        Returns:
            ``slope`` float32 rad, ``atan(|grad ground|)``; ``slope_dir`` float32 rad, the ascent
            azimuth ``atan2(dh/dy, dh/dx)``; ``lethal`` uint8 0/1, slope above
            ``lethal_slope_deg``; ``vegetation`` uint8 0/1, canopy present; ``height`` float32
            m, the ground at the cell centre; ``canopy`` float32 m.
        """
        rows, cols = shape
        r = float(resolution_m)
        x = ((origin_ix + np.arange(cols) + 0.5) * r)[None, :]
        y = ((origin_iy + np.arange(rows) + 0.5) * r)[:, None]
        h = r / 2.0
        dhdx = (self.ground(x + h, y) - self.ground(x - h, y)) / r
        dhdy = (self.ground(x, y + h) - self.ground(x, y - h)) / r
        dhdx, dhdy = np.broadcast_arrays(dhdx, dhdy)
        slope = np.arctan(np.hypot(dhdx, dhdy))
        canopy = np.broadcast_to(self.canopy(x, y), (rows, cols))
        return {
            "slope": slope.astype(np.float32),
            "slope_dir": np.arctan2(dhdy, dhdx).astype(np.float32),
            "lethal": (slope > math.radians(lethal_slope_deg)).astype(np.uint8),
            "vegetation": (canopy > VEGETATION_MIN_M).astype(np.uint8),
            "height": np.broadcast_to(self.ground(x, y), (rows, cols)).astype(np.float32),
            "canopy": canopy.astype(np.float32),
        }


# ---------------------------------------------------------------------------------------------
# Profile helpers (vectorised, smooth)


def _softplus(t: np.ndarray) -> np.ndarray:
    return np.logaddexp(0.0, t)


def ramp(d: np.ndarray, width_m: float, round_m: float = 0.5) -> np.ndarray:
    """0 for ``d << 0``, 1 for ``d >> width_m``, linear (slope ``1 / width_m``) between, with
    corners rounded over about ``round_m``."""
    k = round_m
    return (k * (_softplus(d / k) - _softplus((d - width_m) / k))) / width_m


def smoothstep(d: np.ndarray, width_m: float) -> np.ndarray:
    """C1 step from 0 (``d <= 0``) to 1 (``d >= width_m``); steepest grade ``1.5 / width_m``."""
    t = np.clip(d / width_m, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _smin(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Smooth minimum of ``a`` and ``b`` over about ``k``."""
    return -k * np.logaddexp(-a / k, -b / k)


def _zero(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.zeros(np.broadcast_shapes(np.shape(x), np.shape(y)))


# ---------------------------------------------------------------------------------------------
# Scenes


def plane(slope_deg: float = 10.0, azimuth_deg: float = 0.0, *, half_extent_m: float = 40.0,
          grid_resolution_m: float = 0.05) -> Scene:
    """A plane through the origin rising at ``slope_deg`` towards azimuth ``azimuth_deg``
    (ENU, counter-clockwise from +x); no vegetation; the path runs along x."""
    g = math.tan(math.radians(slope_deg))
    gx = g * math.cos(math.radians(azimuth_deg))
    gy = g * math.sin(math.radians(azimuth_deg))

    def ground(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return gx * x + gy * y

    return Scene(f"plane({slope_deg:g},{azimuth_deg:g})", ground, _zero,
                 ((-15.0, 0.0), (15.0, 0.0)), half_extent_m=half_extent_m,
                 grid_resolution_m=grid_resolution_m, description="analytic plane")


def street() -> Scene:
    """Test 1: a flat two-lane road along x (|y| < 3.5 m) between 15 cm mountable curbs (rising
    over 1 m, about 13 deg at steepest: traversable grade), a lawn on the north side, and on the
    south side a verge falling gently to a 1.8 m deep drainage ditch with 35 deg sides (lethal)."""
    ditch_y, ditch_depth, bottom_half, side = -11.5, 1.8, 1.0, 1.8 / 0.7

    def ground(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        y = y + 0.0 * x
        curb = 0.15 * smoothstep(np.abs(y) - 3.5, 1.0)
        verge_fall = -0.03 * np.maximum(0.0, -y - 4.5)  # the south verge drains towards the ditch
        u = np.abs(y - ditch_y)
        ditch = -ditch_depth * (1.0 - ramp(u - bottom_half, side, 0.4))
        return curb + verge_fall + ditch

    def canopy(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        # Short lawn grass north of the road: rough, not tall enough to make a false slope.
        return 0.05 * smoothstep(y + 0.0 * x - 5.0, 1.0)

    return Scene("street", ground, canopy, ((-20.0, -1.75), (20.0, -1.75)),
                 description="suburban street: flat road, 15 cm curbs, drainage ditch with steep sides")


def slopes() -> Scene:
    """Test 2: a flat corridor along x (|y| < 4 m, a 2 % longitudinal grade) with the grade
    increasing on either side (to 0.8 north, 0.6 south) up to a plateau; sparse short grass."""

    def side(u: np.ndarray, gmax: float, height: float) -> np.ndarray:
        # Grade grows linearly from 0 to gmax over 6 m, then stays; smooth cap at ``height``.
        u = np.maximum(u, 0.0)
        w = 6.0
        rising = np.where(u < w, gmax * u * u / (2 * w), gmax * (u - w / 2))
        return _smin(rising, np.full_like(rising, height), 0.4)

    def ground(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        north = side(y - 4.0, 0.8, 6.0)
        south = side(-y - 4.0, 0.6, 4.5)
        return 0.02 * x + north + south

    def canopy(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        tufts = np.sin(0.7 * x + 0.3) * np.sin(0.9 * y + 1.1) + np.sin(0.23 * x - 0.5 * y)
        return 0.12 * smoothstep(tufts - 0.8, 0.6)

    return Scene("slopes", ground, canopy, ((-20.0, 0.0), (20.0, 0.0)),
                 description="large slopes, little vegetation: a corridor with steep grades either side")


def _rounded_square(x: np.ndarray, y: np.ndarray, p: float = 8.0) -> np.ndarray:
    return (np.abs(x) ** p + np.abs(y) ** p) ** (1.0 / p)


def berms() -> Scene:
    """Test 3: a 16 m square clearing ringed by 3 m berms with 37 deg sides under dense 0.5 m
    vegetation (which starts inside the clearing and rises gently, so it makes no false lethal
    slope of its own), with entry and exit gaps on the east-west axis. Grass of increasing height
    in the gaps makes false slopes, the "grassy non-slope areas" the filter must keep drivable."""
    inner, side, crest, height = 8.0, 4.0, 2.0, 3.0

    def berm(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        s = _rounded_square(x, y)
        up = ramp(s - inner, side, 0.5)
        down = ramp(s - (inner + side + crest), side, 0.5)
        gap = smoothstep(np.abs(y) - 2.5, 2.5) + 0.0 * x  # 0 inside the gap (|y| < 2.5), 1 beyond 5
        gap = np.where(np.abs(x) > np.abs(y), gap, 1.0)  # gaps only in the east and west walls
        return height * (up - down) * gap

    def ground(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return berm(x, y)

    def canopy(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        s = _rounded_square(x, y)
        on_berm = 0.5 * smoothstep(s - (inner - 3.5), 3.0) * (1.0 - smoothstep(s - 24.0, 2.0))
        # Grass in the gaps: rises 0 -> 0.7 m over 2.5 m going out of the clearing.
        ax = np.abs(x) + 0.0 * y
        in_gap = (1.0 - smoothstep(np.abs(y) - 2.5, 1.0)) * smoothstep(ax - inner, 2.5) * (
            1.0 - smoothstep(ax - (inner + 2 * side + crest + 1.0), 2.5))
        grass = 0.7 * in_gap
        gap_mask = (1.0 - smoothstep(np.abs(y) - 2.0, 1.5)) * (ax > np.abs(y))
        return np.maximum(on_berm * (1.0 - gap_mask), grass)

    return Scene("berms", ground, canopy, ((-24.0, 0.0), (24.0, 0.0)),
                 description="large berms round a clearing under dense vegetation, grassy gaps")


def _polyline_distance(x: np.ndarray, y: np.ndarray, path: tuple[tuple[float, float], ...]) -> np.ndarray:
    best = None
    for (ax, ay), (bx, by) in zip(path[:-1], path[1:]):
        dx, dy = bx - ax, by - ay
        t = np.clip(((x - ax) * dx + (y - ay) * dy) / (dx * dx + dy * dy), 0.0, 1.0)
        d = np.hypot(x - (ax + t * dx), y - (ay + t * dy))
        best = d if best is None else np.minimum(best, d)
    return best  # type: ignore[return-value]


def cluttered(seed: int = 7) -> Scene:
    """Test 4: undulating ground with three steep mounds (2.5-3.5 m, lethal flanks) and patchy
    vegetation of varying height (0.2-1.0 m, soft or sharp edges), one patch on a mound's flank."""
    rng = np.random.default_rng(seed)
    path = ((-24.0, -4.0), (-8.0, 2.0), (6.0, -2.0), (24.0, 3.0))
    # Undulation: a few long-wave sinusoids, grade well below lethal.
    waves = [(rng.uniform(0.08, 0.2), rng.uniform(8.0, 20.0), rng.uniform(0, 2 * math.pi),
              rng.uniform(0, 2 * math.pi)) for _ in range(5)]
    mounds = np.array([(-12.0, 12.0, 3.0, 3.5), (10.0, -12.0, 3.5, 4.0), (16.0, 13.0, 2.5, 3.0)])
    # One patch on the flank of a mound: vegetation on real grade, where the filter can err.
    patches = [(6.5, -9.0, 3.0, 0.8, 1.5)]
    while len(patches) < 16:
        cx, cy = rng.uniform(-30, 30, size=2)
        radius = rng.uniform(2.0, 5.0)
        if _polyline_distance(np.array(cx), np.array(cy), path) < radius + 3.0:
            continue
        patches.append((cx, cy, radius, rng.uniform(0.2, 1.0), rng.uniform(0.5, 2.5)))
    patch_arr = np.array(patches)

    def ground(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        z = 0.0 * x + 0.0 * y
        for amp, wl, ang, ph in waves:
            z = z + amp * np.sin(2 * math.pi / wl * (x * math.cos(ang) + y * math.sin(ang)) + ph)
        for mx, my, mh, ms in mounds:
            z = z + mh * np.exp(-((x - mx) ** 2 + (y - my) ** 2) / (2 * ms * ms))
        return z

    def canopy(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        c = 0.0 * x + 0.0 * y
        for px, py, pr, ph, pe in patch_arr:
            c = np.maximum(c, ph * smoothstep(pr - np.hypot(x - px, y - py), pe))
        return c

    return Scene("cluttered", ground, canopy, path,
                 description="cluttered slopes with patchy vegetation of varying height")


def ridge() -> Scene:
    """Test 5: a natural bridge along x, 7 m wide on top, falling 5 m to valley floors on both
    sides at 29 deg, steeper than the lowest ring (lethal negative slopes, seen from the top only
    obliquely, looking along the ridge)."""

    def ground(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        u = np.abs(y) - 3.5 + 0.0 * x
        return -5.0 * ramp(u, 5.0 / 0.55, 0.8)

    return Scene("ridge", ground, _zero, ((-20.0, 0.0), (20.0, 0.0)),
                 description="a ridge / natural bridge with negative slopes on both sides")


def vegetation() -> Scene:
    """The false-slope case: flat ground, the path in the clear, vegetation of increasing height
    beside it. North: a band rising 0 -> 1 m over 2.5 m from y = 4.5 m. South: clumps 0.6-1.0 m
    tall with 2-2.5 m edges. Every slope in the ground cloud here is vegetation."""
    clumps = ((-16.0, -9.5, 4.0, 0.6, 2.0), (-5.0, -10.0, 4.0, 0.8, 2.5),
              (6.0, -9.5, 4.0, 1.0, 2.5), (17.0, -10.5, 4.5, 0.9, 2.0))

    def canopy(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        c = 1.0 * smoothstep(y - 4.5 + 0.0 * x, 2.5)
        for cx, cy, cr, ch, ce in clumps:
            c = np.maximum(c, ch * smoothstep(cr - np.hypot(x - cx, y - cy), ce))
        return c

    return Scene("vegetation", _zero, canopy, ((-20.0, 0.0), (20.0, 0.0)),
                 description="flat ground under vegetation of increasing height (false slopes)")


#: Scene name -> factory (no arguments needed).
def hillside() -> Scene:
    """A 3 m ridge along x, endless, with 22 deg flanks (from |y| = 2 m to 9.4 m) and a flat top,
    between start (-10, -12) and goal (10, 12); no vegetation. The straight line crosses the
    flanks 40 deg off their fall line, where a vehicle would roll 15 deg: steep enough to roll one
    driving across, not to stop one climbing it (the heading-aware case). ``path`` is the straight line."""
    height, top_half, flank_deg = 3.0, 2.0, 22.0
    flank = height / math.tan(math.radians(flank_deg))

    def ground(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        y = y + 0.0 * x
        return height * (1.0 - ramp(np.abs(y) - top_half, flank, 0.3))

    return Scene("hillside", ground, _zero, ((-10.0, -12.0), (10.0, 12.0)),
                 description="a 3 m ridge with 22 deg flanks across the way from start to goal")


def test6() -> Scene:
    """The paper's Test 6: the goal behind a 2.5 m berm with 35 deg flanks, 20 m long across the
    straight line from start (-12, 0) to goal (12, 0), with a way round its ends. ``path`` is the
    way round (start first, goal last), which a planner must find; the straight line crosses it."""
    height, crest_half, flank_deg, half_length = 2.5, 1.0, 35.0, 10.0
    flank = height / math.tan(math.radians(flank_deg))

    def ground(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        across = 1.0 - ramp(np.abs(x) - crest_half, flank, 0.3)
        along = 1.0 - smoothstep(np.abs(y) - half_length, 2.0)
        return height * across * along

    return Scene("test6", ground, _zero, ((-12.0, 0.0), (-12.0, 16.0), (12.0, 16.0), (12.0, 0.0)),
                 description="paper Test 6: a 2.5 m berm between start and goal, with a way round")


SCENES: dict[str, Callable[[], Scene]] = {
    "street": street,
    "slopes": slopes,
    "berms": berms,
    "cluttered": cluttered,
    "ridge": ridge,
    "vegetation": vegetation,
    "hillside": hillside,
    "test6": test6,
    "plane": plane,
}


def get_scene(name: str) -> Scene:
    """The scene registered as ``name``; ``ValueError`` naming the choices otherwise."""
    try:
        return SCENES[name]()
    except KeyError:
        raise ValueError(f"unknown scene {name!r}; choose one of {', '.join(SCENES)}") from None
