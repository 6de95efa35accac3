"""The entry point: one ground cloud and the vehicle pose in, an immutable snapshot out.

:class:`SlopeMapper` runs the steps in turn, each in its own module: the instantaneous map of the
cloud (:mod:`~slopemap.core.instant`), the obstacles (:mod:`~slopemap.core.obstacles`), the
fusion into the state carried between clouds (:mod:`~slopemap.core.fuse`,
:mod:`~slopemap.core.state`), and the lethal, traverse and snapshot layers
(:mod:`~slopemap.core.assemble`).
"""

from __future__ import annotations

import math

import numpy as np

from slopemap.core import assemble, fusion, grid, layers, lethal, stages
from slopemap.core.fuse import fuse_roughness, fuse_slope, within_range
from slopemap.core.instant import bin_cloud, instant_map
from slopemap.core.kernels import NUMPY, Kernels
from slopemap.core.obstacles import update_obstacles
from slopemap.core.params import CoreParams
from slopemap.core.pose import Pose
from slopemap.core.snapshot import MapSnapshot, UpdateStats
from slopemap.core.state import FusedState

__all__ = ["FusedState", "MapSnapshot", "SlopeMapper", "UpdateStats"]

#: Sensor places whose distances and variances a mapper keeps: a parked vehicle's, and a second sensor's.
_WEIGHTS_KEPT = 2


class SlopeMapper:
    """SwRI's ground-slope mapping: a rolling fused slope map and its lethal cost map, and (extension,
    ``core.traverse``) the headings and speed a vehicle may take on each cell.

    Not thread-safe: one caller drives it. Each :meth:`update` returns a new :class:`MapSnapshot`
    whose arrays are read-only and are never changed by later updates.

    Args:
        params: the method's parameters (defaults reproduce the paper).
        kernels: the loops over every point or cell (:mod:`slopemap.core.kernels`); every set gives
            the same map, bit for bit.
    """

    def __init__(self, params: CoreParams | None = None, kernels: Kernels = NUMPY) -> None:
        self.params = params or CoreParams()
        self.kernels = kernels
        self._state: FusedState | None = None
        self._seq = 0
        self._snapshot: MapSnapshot | None = None
        # (origin, sensor) -> (distance, variance): read-only grids, computed again whenever either moves
        self._weights: dict[tuple[int, int, float, float], tuple[np.ndarray, np.ndarray]] = {}
        self._weights_of: tuple[object, object] = (None, None)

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

        # Step 1, with the obstacles before the fill, which they may bar.
        binned = bin_cloud(xyz_map, roughness, ix0, iy0, p, self.kernels)
        # a wild return's cell is a hole, not ground, before anything reads the cloud's cells
        spikes = stages.spike_cells(binned.height, binned.valid, p.instant.spike_max_m,
                                    candidates_of=self.kernels.spike_candidates,
                                    verdicts_of=self.kernels.spike_verdicts) \
            | stages.mixed_cells(binned, p.instant.spike_max_m)
        binned = stages.without_cells(binned, spikes)
        barrier = None
        if p.obstacles.enabled:
            before = state.arrays.get("obstacle")
            state, obstacle, obstacle_known = update_obstacles(state, obstacle_xyz_map, binned, ix0, iy0, p)
            if p.obstacles.ground_beneath_unknown:
                barrier = obstacle & ~binned.valid  # its unseen cells: fill neither from nor across them
                # What was fused before the obstacle stood there is not its ground; ground seen in
                # its cell since (under a branch, between stems) is, and stays when next occluded.
                new = obstacle if before is None else obstacle & ~before
                state = state.forgotten(new & ~binned.valid)
        instant = instant_map(binned, barrier, p, self.kernels)

        # Steps 2 and 3, weighted by the distance from the sensor.
        sx_m, sy_m = (vx_m, vy_m) if sensor_xy_m is None else (float(sensor_xy_m[0]), float(sensor_xy_m[1]))
        if not (math.isfinite(sx_m) and math.isfinite(sy_m)):
            raise ValueError(f"sensor position must be finite, got {sensor_xy_m}")
        place = (ix0, iy0, sx_m, sy_m)
        distance_m, v_new = self._distance_weights(place)
        observed = within_range(instant.grad_ok, distance_m, p.fusion.max_range_m)
        state, slope = fuse_slope(state, instant, v_new, observed, p.fusion, self.kernels)
        state, rough = fuse_roughness(state, instant, distance_m, v_new, p.fusion, r, self.kernels)
        self._keep_weights(place, distance_m, v_new)

        # Step 4, then the extensions' layers.
        lethal_map = assemble.lethal_map(slope, rough, p.lethal, r, self.kernels)
        obstacle_layers: dict[str, np.ndarray] = {}
        lethal_known = slope.known  # an obstacle folded into the cost is known where the slope is not
        if p.obstacles.enabled:
            if p.obstacles.in_cost:
                lethal_map = assemble.with_obstacles(lethal_map, obstacle)
                lethal_known = slope.known | obstacle
            obstacle_layers[layers.OBSTACLE] = lethal.mask_layer(obstacle, obstacle_known)
        # What a vehicle may do there: not a step of the paper; no layers when disabled.
        traverse_layers = (assemble.traverse_layers(slope, rough, lethal_map, p.traverse, p.lethal.kernel_cells(r),
                                                    self.kernels) if p.traverse.enabled else {})

        # Step 5.
        self._state = state
        self._seq += 1
        self._snapshot = MapSnapshot(
            seq=self._seq, stamp_ns=vehicle.stamp_ns, resolution_m=r, origin_ix=ix0, origin_iy=iy0,
            vehicle=vehicle,
            layers=assemble.snapshot_layers(instant, slope, rough, lethal_map, {**traverse_layers, **obstacle_layers},
                                            lethal_known),
            stats=assemble.update_stats(int(np.shape(xyz_map)[0]), instant, observed, moved,
                                        int(np.count_nonzero(spikes))),
        )
        return self._snapshot

    def _distance_weights(self, place: tuple[int, int, float, float]) -> tuple[np.ndarray, np.ndarray]:
        """The distance from the sensor to every cell centre, m, read-only, and the measurement
        variance v_new(d) of eq. 4, a writable array of this update's own: float32 ``(N, N)`` each,
        as :func:`grid.cell_distances` and :func:`fusion.measurement_variance` give them.

        ``place`` is ``(origin_ix, origin_iy, sensor x m, sensor y m)``. Both grids are pure functions
        of it and the parameters, which a stationary vehicle repeats cloud after cloud: the last
        few are kept (:meth:`_keep_weights`). The variance goes to the kernels as a copy, as they had
        a fresh array before: a compiled set builds its loops for read-only arrays apart.
        """
        p = self.params
        if self._weights_of[0] is not p.grid or self._weights_of[1] is not p.fusion:
            self._weights.clear()  # the parameters were replaced
            self._weights_of = (p.grid, p.fusion)
        kept = self._weights.get(place)
        if kept is not None:
            return kept[0], kept[1].copy()
        origin_ix, origin_iy, sx_m, sy_m = place
        n, r = p.grid.cells, p.grid.resolution_m
        distance_m = grid.cell_distances(origin_ix, origin_iy, (n, n), r, sx_m, sy_m)
        distance_m.flags.writeable = False
        return distance_m, fusion.measurement_variance(distance_m, p.fusion)

    def _keep_weights(self, place: tuple[int, int, float, float], distance_m: np.ndarray, v_new: np.ndarray) -> None:
        """Keeps what :meth:`_distance_weights` computed for ``place``, read-only from now on (the
        kernels that read it are done), in place of the oldest when full."""
        if place in self._weights:
            return
        v_new.flags.writeable = False
        if len(self._weights) >= _WEIGHTS_KEPT:
            del self._weights[next(iter(self._weights))]
        self._weights[place] = (distance_m, v_new)

    def _state_at(self, origin_ix: int, origin_iy: int) -> tuple[FusedState, tuple[int, int]]:
        """The fused state moved to the window origin, and the ``(dx, dy)`` move in cells."""
        if self._state is None:
            return FusedState.empty(origin_ix, origin_iy, self.params.grid.cells,
                                    self.params.fusion.slope_fusion), (0, 0)
        moved = (origin_ix - self._state.origin_ix, origin_iy - self._state.origin_iy)
        return self._state.moved_to(origin_ix, origin_iy), moved
