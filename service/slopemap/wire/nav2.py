"""What Nav2 reads without code: the speed limit as a SpeedFilter mask, and the filter's info message.

Nav2's SpeedFilter (nav2_costmap_2d) reads a nav_msgs/OccupancyGrid mask and a
nav2_msgs/CostmapFilterInfo that says how to read it. With ``type`` 1 (SPEED_FILTER_PERCENT),
``base`` 0 and ``multiplier`` 1, the speed limit of a cell is ``base + multiplier * mask`` percent
of the robot's maximum speed; a mask value of 0 means no limit and -1 unknown.
"""

from __future__ import annotations

import numpy as np

from slopemap.core.layers import SPEED_LIMIT
from slopemap.core.snapshot import MapSnapshot
from slopemap.wire.cdr import COSTMAP_FILTER_INFO, TYPESTORE, encode_occupancy_grid_cdr, header_cdr, serialize

#: nav2_msgs/CostmapFilterInfo ``type`` of a speed mask in percent (SPEED_FILTER_PERCENT).
SPEED_FILTER_PERCENT = 1
#: Mask value for a cell whose speed limit is unknown (OccupancyGrid's unknown).
MASK_UNKNOWN = -1


def speed_mask(speed_limit_mps: np.ndarray, max_speed_mps: float) -> np.ndarray:
    """Nav2 SpeedFilter percent mask of a ``speed_limit`` layer; ``(H, W)`` int8.

    Each known cell is ``round(100 * speed / max_speed_mps)`` clipped to [1, 100]: 1 % is the
    slowest the encoding can say (0 would mean "no limit"), so a lethal cell (speed 0) is 1 and is
    kept out of plans by the costmap, not by the filter; speeds at or above the maximum are 100.
    Unknown cells (NaN) are -1.

    Parameters
    ----------
    speed_limit_mps : (H, W) float32 array
        The ``speed_limit`` layer, m/s, NaN unknown.
    max_speed_mps : float
        The speed that 100 % stands for, m/s (``core.traverse.max_speed_mps``), > 0.
    """
    if not (np.isfinite(max_speed_mps) and max_speed_mps > 0):
        raise ValueError(f"max_speed_mps must be > 0, got {max_speed_mps}")
    speed = np.asarray(speed_limit_mps, dtype=np.float32)
    known = np.isfinite(speed)
    percent = np.clip(np.rint(np.where(known, speed, 0.0) * np.float32(100.0 / max_speed_mps)), 1, 100)
    return np.where(known, percent, MASK_UNKNOWN).astype(np.int8)


def encode_speed_mask_cdr(snapshot: MapSnapshot, frame_id: str, max_speed_mps: float) -> bytes:
    """nav_msgs/OccupancyGrid of :func:`speed_mask` on the snapshot's window (the costmap's geometry)."""
    return encode_occupancy_grid_cdr(snapshot, frame_id, speed_mask(snapshot.layers[SPEED_LIMIT], max_speed_mps))


def encode_costmap_filter_info_cdr(stamp_ns: int, frame_id: str, filter_mask_topic: str, *,
                                   filter_type: int = SPEED_FILTER_PERCENT, base: float = 0.0,
                                   multiplier: float = 1.0) -> bytes:
    """nav2_msgs/CostmapFilterInfo: which mask topic the filter reads and how (``speed = base +
    multiplier * mask``)."""
    msg = TYPESTORE.types[COSTMAP_FILTER_INFO](header=header_cdr(stamp_ns, frame_id), type=filter_type,
                                               filter_mask_topic=filter_mask_topic, base=float(base),
                                               multiplier=float(multiplier))
    return serialize(msg, COSTMAP_FILTER_INFO)
