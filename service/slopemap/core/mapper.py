"""The entry point: one ground cloud and the vehicle pose in, an immutable snapshot out."""

from __future__ import annotations

import dataclasses
import math
import types

import cv2
import numpy as np

from slopemap.core import fusion, grid, lethal, ops, stages
from slopemap.core import layers as L
from slopemap.core.params import CoreParams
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


class SlopeMapper:
    """SwRI's ground-slope mapping: a rolling fused slope map and its lethal cost map.

    Not thread-safe: one caller drives it. Each :meth:`update` returns a new :class:`MapSnapshot`
    whose arrays are read-only and are never changed by later updates.

    Args:
        params: the method's parameters (defaults reproduce the paper).
    """

    def __init__(self, params: CoreParams | None = None) -> None:
        self.params = params or CoreParams()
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

    def update(self, xyz_map: np.ndarray, roughness: np.ndarray | None, vehicle: Pose) -> MapSnapshot:
        """Fuse one ground cloud.

        Args:
            xyz_map: ``(N, 3)`` float32/float64 points in the map frame, m.
            roughness: ``(N,)`` per-point roughness in [0, 1], or None when the cloud has none.
            vehicle: the vehicle pose in the map frame at the cloud's stamp.

        Returns:
            The snapshot of every layer after this update.
        """
        p = self.params
        r = p.grid.resolution_m
        n = p.grid.cells
        vx, vy = float(vehicle.position[0]), float(vehicle.position[1])
        if not (math.isfinite(vx) and math.isfinite(vy)):
            raise ValueError(f"vehicle position must be finite, got {vehicle.position}")
        ix0, iy0 = grid.centred_origin(vx, vy, r, n)
        fp = p.fusion
        if self._state is None:
            state, moved = FusedState.empty(ix0, iy0, n, fp.slope_fusion), (0, 0)
        else:
            moved = (ix0 - self._state.origin_ix, iy0 - self._state.origin_iy)
            state = self._state.moved_to(ix0, iy0)
        shape = (n, n)

        # The instantaneous map.
        binned = stages.bin_points(xyz_map, roughness, origin_ix=ix0, origin_iy=iy0, shape=shape,
                                   resolution_m=r, min_points=p.instant.min_points_per_cell)
        max_cells = int(math.floor(p.instant.hole_fill_max_m / r + 1e-9))
        filled, valid = stages.fill_holes(binned.channels, binned.valid, max_cells=max_cells,
                                          passes=p.instant.hole_fill_passes)
        # (C, H, W): height, then roughness if any; the fill leaves its unfilled cells at 0.
        smoothed = stages.smooth_masked(filled, valid, invalid_is_zero=True)
        height = smoothed[0]
        support = stages.fully_supported(valid) if p.instant.gradient_full_support else valid
        gx, gy, grad_ok = stages.gradient(height, support, r)

        # Fusion over time (eqs. 4-10).
        distance = grid.cell_distances(ix0, iy0, shape, r, vx, vy)
        v_new = fusion.measurement_variance(distance, fp)
        observed = grad_ok if math.isinf(fp.max_range_m) else grad_ok & (distance <= fp.max_range_m)
        if fp.slope_fusion == "vector":
            fx, fy, g_var, g_known = fusion.update_vector(
                state["grad_x"], state["grad_y"], fusion.predict(state["grad_var"], state["grad_known"], fp),
                state["grad_known"], gx, gy, v_new, observed, fp)
            state = state.replaced(grad_x=fx, grad_y=fy, grad_var=g_var, grad_known=g_known)
            grad_norm2 = ops.norm2(fx, fy)
            slope, slope_dir = stages.slope_and_direction(fx, fy, norm2=grad_norm2)
            slope_known = g_known
            slope_var = g_var
            # Delta method, rad^2; inf where the fused gradient is exactly zero.
            dir_var = cv2.divide(g_var, grad_norm2)
        else:
            slope_new, dir_new = stages.slope_and_direction(gx, gy)
            slope, slope_var, slope_known = fusion.update_scalar(
                state["slope"], fusion.predict(state["slope_var"], state["slope_known"], fp),
                state["slope_known"], slope_new, v_new, observed, fp)
            dir_observed = observed
            if fp.direction_min_slope_deg > 0.0:
                dir_observed = observed & (slope_new >= math.radians(fp.direction_min_slope_deg))
            slope_dir, dir_var, dir_known = fusion.update_angle(
                state["slope_dir"], fusion.predict(state["slope_dir_var"], state["dir_known"], fp),
                state["dir_known"], dir_new, v_new, dir_observed, fp)
            state = state.replaced(slope=slope, slope_var=slope_var, slope_known=slope_known,
                                   slope_dir=slope_dir, slope_dir_var=dir_var, dir_known=dir_known)
            # The vegetation test needs the ascent as a vector; a cell without a direction has none.
            tan_slope = np.where(dir_known, np.tan(slope), 0.0)
            fx, fy = tan_slope * np.cos(slope_dir), tan_slope * np.sin(slope_dir)

        # Roughness: fused directly, then its gradient.
        rough, rough_var, rough_known = state["roughness"], state["roughness_var"], state["roughness_known"]
        if binned.roughness is not None:
            rough_smooth = smoothed[1]
            rough_observed = valid if math.isinf(fp.max_range_m) else valid & (distance <= fp.max_range_m)
            rough, rough_var, rough_known = fusion.update_scalar(
                rough, fusion.predict(rough_var, rough_known, fp), rough_known,
                rough_smooth, v_new, rough_observed, fp)
            state = state.replaced(roughness=rough, roughness_var=rough_var, roughness_known=rough_known)
        if rough_known.any():
            rgx, rgy, rgrad_ok = stages.gradient(rough, rough_known, r)
            rough_grad = ops.select(rgrad_ok, ops.hypot(rgx, rgy), np.full(shape, np.nan, np.float32))
        else:  # clouds without roughness: the layer stays unknown and the filter idle
            rgx = rgy = rough_grad = rough
            rgrad_ok = rough_known

        # Lethal map.
        lp = p.lethal
        with np.errstate(invalid="ignore"):
            candidate = slope_known & (slope > math.radians(lp.lethal_slope_deg))
        vegetation = lethal.vegetation_mask(candidate, fx, fy, rgx, rgy, rgrad_ok, lp)
        lethal_mask = lethal.open_close(candidate & ~vegetation, lp.kernel_cells(r)) & slope_known
        cost = lethal.cost_layer(slope, slope_known, lethal_mask, lp)

        self._state = state
        self._seq += 1
        # Fused arrays hold NaN wherever their cell is unknown (they start NaN, and only
        # observed cells take finite measurements), so they go out as they are.
        layer_arrays = {
            L.SLOPE: slope,
            L.SLOPE_DIR: slope_dir,
            L.SLOPE_VAR: slope_var,
            L.SLOPE_DIR_VAR: dir_var,
            L.ROUGHNESS: rough,
            L.ROUGHNESS_VAR: rough_var,
            L.ROUGHNESS_GRAD: rough_grad,
            L.HEIGHT: height,
            L.LETHAL: lethal.mask_layer(lethal_mask, slope_known),
            L.VEGETATION: lethal.mask_layer(vegetation, slope_known),
            L.COST: cost,
        }
        stats = UpdateStats(
            points_in=int(np.shape(xyz_map)[0]),
            points_nonfinite=binned.points_nonfinite,
            points_outside=binned.points_outside,
            cells_observed=int(np.count_nonzero(binned.valid)),
            cells_filled=int(np.count_nonzero(valid)) - int(np.count_nonzero(binned.valid)),
            cells_fused=int(np.count_nonzero(observed)),
            moved_cells=moved,
        )
        self._snapshot = MapSnapshot(
            seq=self._seq, stamp_ns=vehicle.stamp_ns, resolution_m=r, origin_ix=ix0, origin_iy=iy0,
            vehicle=vehicle,
            layers=types.MappingProxyType({k: _frozen(v.astype(L.DTYPE[k], copy=False)) for k, v in layer_arrays.items()}),
            stats=stats,
        )
        return self._snapshot
