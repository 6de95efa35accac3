"""The costmap as a navigation stack receives it: the CDR nav_msgs/OccupancyGrid the service
publishes on ``keys.costmap`` (-1 unknown, 0 free, 1..99 graded, 100 lethal)."""

from __future__ import annotations

import dataclasses

import numpy as np

from slopemap import wire
from slopemap.client.map import ClientError


@dataclasses.dataclass(frozen=True)
class Costmap:
    """One costmap.

    Attributes:
        stamp_ns: stamp of the cloud behind it, ns.
        frame_id: the map frame.
        resolution_m: cell side, m.
        origin_m: ``(x, y)`` of the min corner of cell ``[0, 0]``, m.
        cost: int8 ``(rows, cols)``, row = y, row 0 at the smallest y.
    """

    stamp_ns: int
    frame_id: str
    resolution_m: float
    origin_m: tuple[float, float]
    cost: np.ndarray

    @classmethod
    def from_cdr(cls, payload: bytes | memoryview) -> Costmap:
        """Decode one OccupancyGrid; :class:`ClientError` (``bad_reply``) if it does not decode."""
        try:
            stamp_ns, frame_id, resolution_m, origin_m, data = wire.decode_occupancy_grid_cdr(payload)
        except (wire.WireError, ValueError, TypeError, KeyError, IndexError) as exc:
            raise ClientError("bad_reply", f"the costmap does not decode: {exc}") from None
        return cls(stamp_ns, frame_id, resolution_m, origin_m, data)

    def cell(self, x_m: float, y_m: float) -> tuple[int, int]:
        """``(row, col)`` of the cell holding ``(x_m, y_m)`` (may be outside the grid)."""
        return (int(np.floor((y_m - self.origin_m[1]) / self.resolution_m)),
                int(np.floor((x_m - self.origin_m[0]) / self.resolution_m)))

    def value(self, x_m: float, y_m: float) -> int:
        """The cost at ``(x_m, y_m)``; -1 (unknown) outside the grid."""
        r, c = self.cell(x_m, y_m)
        rows, cols = self.cost.shape
        return int(self.cost[r, c]) if 0 <= r < rows and 0 <= c < cols else -1
