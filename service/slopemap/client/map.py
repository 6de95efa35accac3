"""The latest map as a client holds it: layers as numpy arrays, and what a planner asks of a cell."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import numpy as np

from slopemap.core.layers import HEADINGS_BLOCKED, SLOPE, SPEED_LIMIT, UNKNOWN_U16
from slopemap.core.pose import Pose
from slopemap.wire import GridMap, grid_map_arrays


class ClientError(Exception):
    """The map could not be had or read; ``reason`` is a short code (``no_reply``, ``refused``,
    ``bad_reply``, ``missing_layer``, ``no_heading_bins``), ``str()`` the sentence."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


@dataclasses.dataclass(frozen=True)
class SlopeMap:
    """One map from the service.

    Attributes:
        seq: the service's update counter.
        stamp_ns: stamp of the cloud behind the map, ns.
        frame_id: the map frame.
        resolution_m: cell side, m.
        origin_m: ``(x, y)`` of the min corner of cell ``[0, 0]``, m.
        vehicle: the vehicle pose at ``stamp_ns``.
        layers: name -> read-only ``(rows, cols)`` array, row = y, row 0 at the smallest y; dtypes
            and unknown values as in the wire contract (NaN, 255, 0xFFFF, -1).
        heading_bins: N of ``headings_blocked`` (bit k = heading 2 pi k / N), None without it.
        age_s: time since the map's cloud arrived at the service, s (None if not said).
        stale: the service marks the map stale (None if not said).
    """

    seq: int
    stamp_ns: int
    frame_id: str
    resolution_m: float
    origin_m: tuple[float, float]
    vehicle: Pose
    layers: Mapping[str, np.ndarray]
    heading_bins: int | None = None
    age_s: float | None = None
    stale: bool | None = None

    @classmethod
    def from_gridmap(cls, gridmap: GridMap, *, heading_bins: int | None = None, age_s: float | None = None,
                     stale: bool | None = None) -> SlopeMap:
        """The map of a decoded GridMap message (``age_s``/``stale`` default to the message's)."""
        v = gridmap.vehicle
        stamp = gridmap.header.stamp
        return cls(seq=gridmap.seq, stamp_ns=stamp.sec * 1_000_000_000 + stamp.nanosec,
                   frame_id=gridmap.header.frame_id, resolution_m=gridmap.resolution,
                   origin_m=(gridmap.origin.x, gridmap.origin.y),
                   vehicle=Pose(0, (v.position.x, v.position.y, v.position.z),
                                (v.orientation.x, v.orientation.y, v.orientation.z, v.orientation.w)),
                   layers=grid_map_arrays(gridmap), heading_bins=heading_bins,
                   age_s=gridmap.age_s if age_s is None else age_s, stale=gridmap.stale if stale is None else stale)

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)`` of every layer."""
        return tuple(next(iter(self.layers.values())).shape) if self.layers else (0, 0)  # type: ignore[return-value]

    def layer(self, name: str) -> np.ndarray:
        """The layer ``name``; :class:`ClientError` (``missing_layer``) if the map does not carry it."""
        try:
            return self.layers[name]
        except KeyError:
            raise ClientError("missing_layer", f"the map has no layer {name!r}; it has {', '.join(self.layers)}"
                              ) from None

    def world_to_cell(self, x_m: float, y_m: float) -> tuple[int, int] | None:
        """``(row, col)`` of the cell holding map-frame point ``(x_m, y_m)``, None outside the window."""
        col = math.floor((x_m - self.origin_m[0]) / self.resolution_m)
        row = math.floor((y_m - self.origin_m[1]) / self.resolution_m)
        rows, cols = self.shape
        return (row, col) if 0 <= row < rows and 0 <= col < cols else None

    def cell_centre(self, cell: tuple[int, int]) -> tuple[float, float]:
        """Map-frame ``(x, y)`` of the centre of ``(row, col)``, m."""
        row, col = cell
        return (self.origin_m[0] + (col + 0.5) * self.resolution_m, self.origin_m[1] + (row + 0.5) * self.resolution_m)

    def known(self, cell: tuple[int, int]) -> bool:
        """True when the slope of ``cell`` is known."""
        return bool(np.isfinite(self.layer(SLOPE)[cell]))

    def blocked_bits(self, cell: tuple[int, int]) -> int:
        """The ``headings_blocked`` bitmask of ``cell`` (0xFFFF unknown)."""
        return int(self.layer(HEADINGS_BLOCKED)[cell])

    def allowed(self, cell: tuple[int, int] | None, heading_rad: float, *, nearest: bool = False) -> bool:
        """May the vehicle drive through ``cell`` heading ``heading_rad`` (map frame, from +x
        counter-clockwise)?

        By default a heading between two bins is allowed only when both neighbouring bins are (the
        stricter of the two); ``nearest=True`` reads the nearest bin alone. A cell outside the window
        or unknown is never allowed.
        """
        if cell is None:
            return False
        bits = self.blocked_bits(cell)
        if bits == UNKNOWN_U16:
            return False
        n = self.heading_bins
        if n is None:
            raise ClientError("no_heading_bins",
                              "the map does not say its heading_bins; pass heading_bins= to latest()")
        pos = (heading_rad / (2.0 * math.pi) * n) % n  # in bins, [0, n)
        lo = math.floor(pos)
        frac = pos - lo
        if nearest:
            bins = {(lo + (frac >= 0.5)) % n}
        elif frac < 1e-9 or frac > 1.0 - 1e-9:  # on a bin: that bin alone
            bins = {round(pos) % n}
        else:
            bins = {lo % n, (lo + 1) % n}
        return not any(bits >> k & 1 for k in bins)

    def speed_limit(self, cell: tuple[int, int] | None) -> float:
        """The speed limit of ``cell``, m/s: NaN outside the window or where unknown, 0 on lethal."""
        if cell is None:
            return math.nan
        return float(self.layer(SPEED_LIMIT)[cell])
