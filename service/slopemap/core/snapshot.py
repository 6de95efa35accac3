"""The immutable result of a map update."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

from slopemap.core.pose import Pose


@dataclasses.dataclass(frozen=True)
class UpdateStats:
    """What one update did with its points.

    Attributes:
        points_in: points handed to the update.
        points_nonfinite: dropped for a NaN or inf coordinate (or roughness).
        points_outside: dropped for falling outside the window.
        cells_observed: cells with at least ``min_points_per_cell`` points.
        cells_filled: empty cells given a height by the hole fill.
        cells_fused: cells whose slope state took a measurement.
        cells_spiked: observed cells emptied as wild returns (``core.instant.spike_max_m``).
        moved_cells: ``(dx, dy)`` whole-cell shift of the window before this update.
    """

    points_in: int = 0
    points_nonfinite: int = 0
    points_outside: int = 0
    cells_observed: int = 0
    cells_filled: int = 0
    cells_fused: int = 0
    cells_spiked: int = 0
    moved_cells: tuple[int, int] = (0, 0)


@dataclasses.dataclass(frozen=True)
class MapSnapshot:
    """Every layer of the window after one update, all from that update.

    Arrays are read-only, shaped ``shape = (rows, cols)``, indexed ``[iy - origin_iy, ix - origin_ix]``
    (row = y, row 0 at the smallest y). Cell ``(ix, iy)`` covers
    ``[ix * r, (ix + 1) * r) x [iy * r, (iy + 1) * r)``, r = ``resolution_m``.
    Dtypes and unknown values per layer: :mod:`slopemap.core.layers`.

    Attributes:
        seq: update counter, 1 for the first update after construction or reset.
        stamp_ns: stamp of the cloud of this update, ns.
        resolution_m: cell side, m.
        origin_ix, origin_iy: world lattice index of cell ``[0, 0]``.
        vehicle: the vehicle pose at the cloud's stamp, map frame.
        layers: layer name -> array.
        stats: what the update did with its points.
    """

    seq: int
    stamp_ns: int
    resolution_m: float
    origin_ix: int
    origin_iy: int
    vehicle: Pose
    layers: Mapping[str, np.ndarray]
    stats: UpdateStats = UpdateStats()

    @property
    def shape(self) -> tuple[int, int]:
        return next(iter(self.layers.values())).shape  # type: ignore[return-value]

    @property
    def origin_m(self) -> tuple[float, float]:
        """``(x, y)`` of the min corner of cell ``[0, 0]``, m."""
        return (self.origin_ix * self.resolution_m, self.origin_iy * self.resolution_m)

    def cell_of(self, x_m: float, y_m: float) -> tuple[int, int] | None:
        """``(row, col)`` of the cell holding the map point ``(x_m, y_m)``, or None outside."""
        col = int(np.floor(x_m / self.resolution_m)) - self.origin_ix
        row = int(np.floor(y_m / self.resolution_m)) - self.origin_iy
        rows, cols = self.shape
        return (row, col) if 0 <= row < rows and 0 <= col < cols else None

    def cell_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """``(x, y)`` of every cell centre, m, each float64 of ``shape``."""
        rows, cols = self.shape
        x = (self.origin_ix + np.arange(cols) + 0.5) * self.resolution_m
        y = (self.origin_iy + np.arange(rows) + 0.5) * self.resolution_m
        return np.meshgrid(x, y)
