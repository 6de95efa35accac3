"""The entry point: one ground cloud and the vehicle pose in, an immutable snapshot out."""

from __future__ import annotations

import dataclasses
import math
import types

import cv2
import numpy as np

from slopemap.core import fusion, grid, lethal, ops, stages, traverse
from slopemap.core import layers
from slopemap.core.kernels import NUMPY, Kernels
from slopemap.core.params import CoreParams, FusionParams, LethalParams, TraverseParams
from slopemap.core.pose import Pose
from slopemap.core.snapshot import MapSnapshot, UpdateStats


@dataclasses.dataclass(frozen=True)
class FusedState:
    """The fused map at one window origin: named ``(H, W)`` arrays, never written in place.

    Float arrays (NaN where unknown) and bool ``*_known`` masks. Which arrays exist depends on
    :attr:`FusionParams.slope_fusion`: ``grad_x, grad_y, grad_var, grad_known`` (vector) or
    ``slope, slope_var, slope_known, slope_dir, slope_dir_var, dir_known`` (paper); always
    ``roughness, roughness_var, roughness_known``.
    """

    origin_ix: int
    origin_iy: int
    arrays: types.MappingProxyType

    VECTOR = ("grad_x", "grad_y", "grad_var", "grad_known")
    PAPER = ("slope", "slope_var", "slope_known", "slope_dir", "slope_dir_var", "dir_known")
    ROUGHNESS = ("roughness", "roughness_var", "roughness_known")

    @classmethod
    def empty(cls, origin_ix: int, origin_iy: int, cells: int, slope_fusion: str) -> FusedState:
        names = (cls.VECTOR if slope_fusion == "vector" else cls.PAPER) + cls.ROUGHNESS
        nan = np.full((cells, cells), np.nan, np.float32)
        no = np.zeros((cells, cells), bool)
        return cls(origin_ix, origin_iy,
                   types.MappingProxyType({k: no if k.endswith("_known") else nan for k in names}))

    def __getitem__(self, name: str) -> np.ndarray:
        return self.arrays[name]

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for a in self.arrays.values())

    def replaced(self, **arrays: np.ndarray) -> FusedState:
        return FusedState(self.origin_ix, self.origin_iy, types.MappingProxyType({**self.arrays, **arrays}))

    def forgotten(self, mask: np.ndarray) -> FusedState:
        """The state with the fused ground (slope and roughness) unknown on ``mask`` (bool
        ``(H, W)``); other arrays (the obstacles') as they are."""
        if not mask.any():
            return self
        ground = set(self.VECTOR + self.PAPER + self.ROUGHNESS)
        return self.replaced(**{k: np.where(mask, False if a.dtype == bool else np.nan, a).astype(a.dtype)
                                for k, a in self.arrays.items() if k in ground})

    def moved_to(self, origin_ix: int, origin_iy: int) -> FusedState:
        """The state with the window at a new origin: retained cells exact, entering cells unknown."""
        dx, dy = origin_ix - self.origin_ix, origin_iy - self.origin_iy
        if dx == 0 and dy == 0:
            return self
        moved = {k: grid.shift_window(a, dx, dy, False if a.dtype == bool else np.nan)
                 for k, a in self.arrays.items()}
        return FusedState(origin_ix, origin_iy, types.MappingProxyType(moved))


def _frozen(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


@dataclasses.dataclass(frozen=True)
class _Instant:
    """Step 1, one cloud's instantaneous map; ``(H, W)`` arrays unless stated.

    Attributes:
        binned: the per-cell means before filling.
        valid: bool, cells observed or filled.
        smoothed: ``(C, H, W)`` float32, height (m) then roughness if the cloud has it.
        grad_x, grad_y: float32 Sobel dh/dx, dh/dy, m/m.
        grad_ok: bool, cells whose gradient is valid.
    """

    binned: stages.Binned
    valid: np.ndarray
    smoothed: np.ndarray
    grad_x: np.ndarray
    grad_y: np.ndarray
    grad_ok: np.ndarray

    @property
    def height_m(self) -> np.ndarray:
        return self.smoothed[0]

    @property
    def roughness(self) -> np.ndarray | None:
        """Float32 smoothed roughness, or None when the cloud has none."""
        return None if self.binned.roughness is None else self.smoothed[1]


@dataclasses.dataclass(frozen=True)
class _Slope:
    """Step 2, the fused slope; float32 ``(H, W)``, NaN where unknown, unless stated.

    Attributes:
        slope_rad: magnitude atan(|grad h|).
        dir_rad: azimuth of steepest ascent, (-pi, pi].
        slope_var: variance of the fused slope (v_m).
        dir_var: variance of the fused direction (v_a), rad^2.
        known: bool, cells with a fused slope.
        grad_x, grad_y: the fused ascent as a gradient, m/m; 0 in paper fusion where the
            direction is unknown.
        dir_known: bool, cells whose ascent direction is known.
    """

    slope_rad: np.ndarray
    dir_rad: np.ndarray
    slope_var: np.ndarray
    dir_var: np.ndarray
    known: np.ndarray
    grad_x: np.ndarray
    grad_y: np.ndarray
    dir_known: np.ndarray


@dataclasses.dataclass(frozen=True)
class _Roughness:
    """Step 3, the fused roughness and its gradient; float32 ``(H, W)`` unless stated.

    Attributes:
        value, var: fused roughness in [0, 1] and its variance; NaN where unknown.
        known: bool, cells with a fused roughness.
        grad_x, grad_y: d roughness / dx, dy, 1/m, read only where ``grad_ok``.
        grad_ok: bool, cells whose gradient is valid.
        grad_norm_per_m: |grad roughness|, 1/m; NaN where not ``grad_ok``.
    """

    value: np.ndarray
    var: np.ndarray
    known: np.ndarray
    grad_x: np.ndarray
    grad_y: np.ndarray
    grad_ok: np.ndarray
    grad_norm_per_m: np.ndarray


@dataclasses.dataclass(frozen=True)
class _Lethal:
    """Step 4, the lethal map; ``(H, W)``.

    Attributes:
        mask: bool, lethal cells (after vegetation filter and open/close).
        vegetation: bool, candidates removed as vegetation.
        cost: int8 OccupancyGrid cost.
    """

    mask: np.ndarray
    vegetation: np.ndarray
    cost: np.ndarray


def _within_range(mask: np.ndarray, distance_m: np.ndarray, max_range_m: float) -> np.ndarray:
    """``mask`` limited to cells no farther than ``max_range_m``; bool ``(H, W)``."""
    return mask if math.isinf(max_range_m) else mask & (distance_m <= max_range_m)


def _bin(xyz_map: np.ndarray, roughness: np.ndarray | None, origin_ix: int, origin_iy: int,
         p: CoreParams, kernels: Kernels) -> stages.Binned:
    """Step 1a: bin the cloud's heights (eq. 1)."""
    n = p.grid.cells
    return kernels.bin_points(xyz_map, roughness, origin_ix=origin_ix, origin_iy=origin_iy, shape=(n, n),
                              resolution_m=p.grid.resolution_m, min_points=p.instant.min_points_per_cell)


def _fill(binned: stages.Binned, barrier: np.ndarray | None, max_cells: int, passes: int,
          kernels: Kernels) -> tuple[np.ndarray, np.ndarray]:
    """The line hole fill of ``binned``; with ``barrier`` (bool ``(H, W)``, obstacle cells), no
    hole is filled from or across a barrier cell, and barrier cells without ground stay holes.

    The barrier rides along as one more channel, 1 on barrier cells and 0 on ground: a hole whose
    fill reads a barrier cell in any pass gets a value above 0 there and is left a hole (also when
    its other axis alone would have filled it). The fill kernels are untouched.
    """
    if barrier is None or not barrier.any():
        return kernels.fill_holes(binned.channels, binned.valid, max_cells=max_cells, passes=passes)
    channels = np.concatenate([binned.channels, barrier.astype(np.float32)[None]])
    filled, valid = kernels.fill_holes(channels, binned.valid | barrier, max_cells=max_cells, passes=passes)
    valid &= binned.valid | (filled[-1] == 0.0)
    filled = filled[:-1]
    filled[:, ~valid] = 0.0  # as the fill leaves its holes
    return filled, valid


def _instant(binned: stages.Binned, barrier: np.ndarray | None, p: CoreParams, kernels: Kernels) -> _Instant:
    """Step 1b: fill holes along rows and columns, smooth, Sobel gradient (eqs. 2-3)."""
    r = p.grid.resolution_m
    max_cells = int(math.floor(p.instant.hole_fill_max_m / r + 1e-9))
    filled, valid = _fill(binned, barrier, max_cells, p.instant.hole_fill_passes, kernels)
    # The fill leaves its unfilled cells at 0.
    smoothed = stages.smooth_masked(filled, valid, invalid_is_zero=True)
    support = stages.fully_supported(valid) if p.instant.gradient_full_support else valid
    gx, gy, grad_ok = stages.gradient(smoothed[0], support, r)
    return _Instant(binned, valid, smoothed, gx, gy, grad_ok)


def _fuse_gradient_vector(state: FusedState, instant: _Instant, v_new: np.ndarray, observed: np.ndarray,
                          fp: FusionParams, kernels: Kernels) -> tuple[FusedState, _Slope]:
    """Step 2, ``slope_fusion = "vector"``: fuse (dh/dx, dh/dy), then take slope and azimuth."""
    fx, fy, g_var, g_known = kernels.update_vector(
        state["grad_x"], state["grad_y"], fusion.predict(state["grad_var"], state["grad_known"], fp),
        state["grad_known"], instant.grad_x, instant.grad_y, v_new, observed, fp)
    state = state.replaced(grad_x=fx, grad_y=fy, grad_var=g_var, grad_known=g_known)
    grad_norm2 = ops.norm2(fx, fy)
    slope_rad, dir_rad = stages.slope_and_direction(fx, fy, norm2=grad_norm2)
    # Delta method, rad^2; inf where the fused gradient is exactly zero.
    dir_var = cv2.divide(g_var, grad_norm2)
    # The direction is known wherever the gradient is, but for an exactly zero gradient; such a cell
    # is flat, and flat cells are never steep enough for a direction to matter, so ``g_known`` is
    # kept as the direction's mask rather than paying a full-grid test for zeros.
    return state, _Slope(slope_rad, dir_rad, g_var, dir_var, g_known, fx, fy, g_known)


def _fuse_slope_and_direction(state: FusedState, instant: _Instant, v_new: np.ndarray, observed: np.ndarray,
                              fp: FusionParams, kernels: Kernels) -> tuple[FusedState, _Slope]:
    """Step 2, ``slope_fusion = "paper"``: fuse slope as a scalar and direction as an angle (eqs. 7-8)."""
    slope_new, dir_new = stages.slope_and_direction(instant.grad_x, instant.grad_y)
    slope_rad, slope_var, slope_known = kernels.update_scalar(
        state["slope"], fusion.predict(state["slope_var"], state["slope_known"], fp),
        state["slope_known"], slope_new, v_new, observed, fp)
    dir_observed = observed
    if fp.direction_min_slope_deg > 0.0:
        dir_observed = observed & (slope_new >= math.radians(fp.direction_min_slope_deg))
    dir_rad, dir_var, dir_known = fusion.update_angle(
        state["slope_dir"], fusion.predict(state["slope_dir_var"], state["dir_known"], fp),
        state["dir_known"], dir_new, v_new, dir_observed, fp)
    state = state.replaced(slope=slope_rad, slope_var=slope_var, slope_known=slope_known,
                           slope_dir=dir_rad, slope_dir_var=dir_var, dir_known=dir_known)
    # The vegetation test needs the ascent as a vector; a cell without a direction has none.
    tan_slope = np.where(dir_known, np.tan(slope_rad), 0.0)
    fx, fy = tan_slope * np.cos(dir_rad), tan_slope * np.sin(dir_rad)
    return state, _Slope(slope_rad, dir_rad, slope_var, dir_var, slope_known, fx, fy, dir_known)


def _fuse_slope(state: FusedState, instant: _Instant, v_new: np.ndarray, observed: np.ndarray,
                fp: FusionParams, kernels: Kernels) -> tuple[FusedState, _Slope]:
    """Step 2: the distance-weighted Kalman update of slope and direction (eqs. 4-10)."""
    fuse = _fuse_gradient_vector if fp.slope_fusion == "vector" else _fuse_slope_and_direction
    return fuse(state, instant, v_new, observed, fp, kernels)


def _fuse_roughness(state: FusedState, instant: _Instant, distance_m: np.ndarray, v_new: np.ndarray,
                    fp: FusionParams, resolution_m: float, kernels: Kernels) -> tuple[FusedState, _Roughness]:
    """Step 3: fuse roughness directly (when the cloud has it), then take its gradient."""
    rough, rough_var, rough_known = state["roughness"], state["roughness_var"], state["roughness_known"]
    if instant.roughness is not None:
        rough, rough_var, rough_known = kernels.update_scalar(
            rough, fusion.predict(rough_var, rough_known, fp), rough_known, instant.roughness, v_new,
            _within_range(instant.valid, distance_m, fp.max_range_m), fp)
        state = state.replaced(roughness=rough, roughness_var=rough_var, roughness_known=rough_known)
    if rough_known.any():
        rgx, rgy, rgrad_ok = stages.gradient(rough, rough_known, resolution_m)
        rgrad = ops.select(rgrad_ok, ops.hypot(rgx, rgy), np.full(rough.shape, np.nan, np.float32))
    else:  # no cell has a roughness yet: the layer stays unknown and the filter idle
        rgx = rgy = rgrad = rough
        rgrad_ok = rough_known
    return state, _Roughness(rough, rough_var, rough_known, rgx, rgy, rgrad_ok, rgrad)


def _lethal_layers(slope: _Slope, rough: _Roughness, lp: LethalParams, resolution_m: float) -> _Lethal:
    """Step 4: threshold, vegetation filter, opening then closing, cost."""
    with np.errstate(invalid="ignore"):
        candidate = slope.known & (slope.slope_rad > math.radians(lp.lethal_slope_deg))
    vegetation = lethal.vegetation_mask(candidate, slope.grad_x, slope.grad_y, rough.grad_x, rough.grad_y,
                                        rough.grad_ok, lp)
    mask = lethal.open_close(candidate & ~vegetation, lp.kernel_cells(resolution_m),
                             ~slope.known if lp.open_unknown_as_lethal else None) & slope.known
    return _Lethal(mask, vegetation, lethal.cost_layer(slope.slope_rad, slope.known, mask, lp, vegetation))


def _obstacles(state: FusedState, obstacle_xyz: np.ndarray | None, binned: stages.Binned, ix0: int, iy0: int,
               p: CoreParams) -> tuple[FusedState, np.ndarray, np.ndarray]:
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


def _traverse_layers(slope: _Slope, rough: _Roughness, lethal_map: _Lethal, tp: TraverseParams,
                     kernel_cells: int) -> dict[str, np.ndarray]:
    """What a vehicle may do on each cell (extension): the headings it may not take, its speed limit."""
    return {
        layers.HEADINGS_BLOCKED: traverse.headings_blocked(
            slope.grad_x, slope.grad_y, slope.slope_rad, slope.known, slope.dir_known, lethal_map.mask, tp,
            kernel_cells),
        layers.SPEED_LIMIT: traverse.speed_limit(slope.slope_rad, slope.known, lethal_map.mask, rough.value,
                                                 rough.known, tp),
    }


def _layers(instant: _Instant, slope: _Slope, rough: _Roughness, lethal_map: _Lethal,
            traverse_layers: dict[str, np.ndarray], obstacle_layers: dict[str, np.ndarray],
            lethal_known: np.ndarray) -> types.MappingProxyType:
    """Step 5: every snapshot layer, read-only, in its :data:`layers.DTYPE` and the order of :data:`layers.ALL`."""
    # Fused arrays hold NaN wherever their cell is unknown (they start NaN, and only
    # observed cells take finite measurements), so they go out as they are.
    arrays = {
        layers.SLOPE: slope.slope_rad,
        layers.SLOPE_DIR: slope.dir_rad,
        layers.SLOPE_VAR: slope.slope_var,
        layers.SLOPE_DIR_VAR: slope.dir_var,
        layers.ROUGHNESS: rough.value,
        layers.ROUGHNESS_VAR: rough.var,
        layers.ROUGHNESS_GRAD: rough.grad_norm_per_m,
        layers.HEIGHT: instant.height_m,
        layers.LETHAL: lethal.mask_layer(lethal_map.mask, lethal_known),
        layers.VEGETATION: lethal.mask_layer(lethal_map.vegetation, slope.known),
        layers.COST: lethal_map.cost,
        **traverse_layers,  # then these, as in layers.ALL
        **obstacle_layers,
    }
    return types.MappingProxyType({k: _frozen(v.astype(layers.DTYPE[k], copy=False))
                                   for k, v in arrays.items()})


def _stats(points_in: int, instant: _Instant, observed: np.ndarray, moved: tuple[int, int]) -> UpdateStats:
    """Step 5: what the update did with its points."""
    binned = instant.binned
    cells_observed = int(np.count_nonzero(binned.valid))
    return UpdateStats(
        points_in=points_in,
        points_nonfinite=binned.points_nonfinite,
        points_outside=binned.points_outside,
        cells_observed=cells_observed,
        cells_filled=int(np.count_nonzero(instant.valid)) - cells_observed,
        cells_fused=int(np.count_nonzero(observed)),
        moved_cells=moved,
    )


class SlopeMapper:
    """SwRI's ground-slope mapping: a rolling fused slope map and its lethal cost map, and (extension,
    ``core.traverse``) the headings and speed a vehicle may take on each cell.

    Not thread-safe: one caller drives it. Each :meth:`update` returns a new :class:`MapSnapshot`
    whose arrays are read-only and are never changed by later updates.

    Args:
        params: the method's parameters (defaults reproduce the paper).
        kernels: the binning and hole-fill loops (:mod:`slopemap.core.kernels`); every pair gives
            the same map, bit for bit.
    """

    def __init__(self, params: CoreParams | None = None, kernels: Kernels = NUMPY) -> None:
        self.params = params or CoreParams()
        self.kernels = kernels
        self._state: FusedState | None = None
        self._seq = 0
        self._snapshot: MapSnapshot | None = None

    @property
    def snapshot(self) -> MapSnapshot | None:
        """The latest snapshot, or None before the first update (and after :meth:`reset`)."""
        return self._snapshot

    @property
    def state(self) -> FusedState | None:
        """The fused state behind the latest snapshot (read-only arrays), or None."""
        return self._state

    def reset(self) -> None:
        """Forget the map (after a pose jump or time running backwards)."""
        self._state = None
        self._seq = 0
        self._snapshot = None

    def update(self, xyz_map: np.ndarray, roughness: np.ndarray | None, vehicle: Pose,
               sensor_xy_m: tuple[float, float] | None = None,
               obstacle_xyz_map: np.ndarray | None = None) -> MapSnapshot:
        """Fuse one ground cloud.

        Args:
            xyz_map: ``(N, 3)`` float32/float64 points in the map frame, m.
            roughness: ``(N,)`` per-point roughness in [0, 1], or None when the cloud has none.
            vehicle: the vehicle pose in the map frame at the cloud's stamp.
            sensor_xy_m: where the sensor that took the cloud was, map frame, m: the measurement
                variance v_new(d) (eq. 4) grows with the distance from it (default: the vehicle,
                the paper's; with sensors far apart each cell is weighted by the one that saw it).
                The window stays centred on the vehicle.
            obstacle_xyz_map: ``(M, 3)`` points of things standing on the ground (a segmenter's
                non-ground points above the obstacle height), map frame, m; read only with
                ``core.obstacles.enabled`` (:class:`~slopemap.core.params.ObstacleParams`).

        Returns:
            The snapshot of every layer after this update.
        """
        p = self.params
        r, n = p.grid.resolution_m, p.grid.cells
        vx_m, vy_m = float(vehicle.position[0]), float(vehicle.position[1])
        if not (math.isfinite(vx_m) and math.isfinite(vy_m)):
            raise ValueError(f"vehicle position must be finite, got {vehicle.position}")
        ix0, iy0 = grid.centred_origin(vx_m, vy_m, r, n)
        state, moved = self._state_at(ix0, iy0)

        binned = _bin(xyz_map, roughness, ix0, iy0, p, self.kernels)
        barrier = None
        if p.obstacles.enabled:  # before the fill, which they may bar
            state, obstacle, obstacle_known = _obstacles(state, obstacle_xyz_map, binned, ix0, iy0, p)
            if p.obstacles.ground_beneath_unknown:
                barrier = obstacle
                state = state.forgotten(obstacle & ~binned.valid)
        instant = _instant(binned, barrier, p, self.kernels)
        sx_m, sy_m = (vx_m, vy_m) if sensor_xy_m is None else (float(sensor_xy_m[0]), float(sensor_xy_m[1]))
        if not (math.isfinite(sx_m) and math.isfinite(sy_m)):
            raise ValueError(f"sensor position must be finite, got {sensor_xy_m}")
        distance_m = grid.cell_distances(ix0, iy0, (n, n), r, sx_m, sy_m)
        v_new = fusion.measurement_variance(distance_m, p.fusion)
        observed = _within_range(instant.grad_ok, distance_m, p.fusion.max_range_m)
        state, slope = _fuse_slope(state, instant, v_new, observed, p.fusion, self.kernels)
        state, rough = _fuse_roughness(state, instant, distance_m, v_new, p.fusion, r, self.kernels)
        lethal_map = _lethal_layers(slope, rough, p.lethal, r)
        obstacle_layers: dict[str, np.ndarray] = {}
        lethal_known = slope.known  # an obstacle folded into the cost is known where the slope is not
        if p.obstacles.enabled:
            if p.obstacles.in_cost:
                lethal_map = _Lethal(lethal_map.mask | obstacle, lethal_map.vegetation,
                                     np.where(obstacle, np.int8(layers.COST_LETHAL), lethal_map.cost).astype(np.int8))
                lethal_known = slope.known | obstacle
            obstacle_layers[layers.OBSTACLE] = lethal.mask_layer(obstacle, obstacle_known)
        # What a vehicle may do there: not a step of the paper; no layers when disabled.
        traverse_layers = (_traverse_layers(slope, rough, lethal_map, p.traverse, p.lethal.kernel_cells(r))
                           if p.traverse.enabled else {})

        self._state = state
        self._seq += 1
        self._snapshot = MapSnapshot(
            seq=self._seq, stamp_ns=vehicle.stamp_ns, resolution_m=r, origin_ix=ix0, origin_iy=iy0,
            vehicle=vehicle, layers=_layers(instant, slope, rough, lethal_map, traverse_layers, obstacle_layers,
                                            lethal_known),
            stats=_stats(int(np.shape(xyz_map)[0]), instant, observed, moved),
        )
        return self._snapshot

    def _state_at(self, origin_ix: int, origin_iy: int) -> tuple[FusedState, tuple[int, int]]:
        """The fused state moved to the window origin, and the ``(dx, dy)`` move in cells."""
        if self._state is None:
            return FusedState.empty(origin_ix, origin_iy, self.params.grid.cells,
                                    self.params.fusion.slope_fusion), (0, 0)
        moved = (origin_ix - self._state.origin_ix, origin_iy - self._state.origin_iy)
        return self._state.moved_to(origin_ix, origin_iy), moved
