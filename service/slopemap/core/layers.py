"""Layer names, dtypes and unknown values: part of the wire contract.

Arrays of every layer are shaped ``(rows, cols) = (N, N)``, indexed ``[iy - iy0, ix - ix0]``:
row = y, column = x, row 0 at the smallest y (the nav_msgs/OccupancyGrid convention).
"""

import numpy as np

SLOPE = "slope"  # float32 rad, fused slope magnitude atan(|grad h|)
SLOPE_DIR = "slope_dir"  # float32 rad, fused azimuth of steepest ascent, (-pi, pi]
SLOPE_VAR = "slope_var"  # float32, variance of the fused slope magnitude (v_m)
SLOPE_DIR_VAR = "slope_dir_var"  # float32, variance of the fused direction (v_a); extension
ROUGHNESS = "roughness"  # float32 in [0, 1], fused roughness
ROUGHNESS_VAR = "roughness_var"  # float32, variance of the fused roughness; extension
ROUGHNESS_GRAD = "roughness_grad"  # float32 1/m, |grad roughness| of the fused roughness
HEIGHT = "height"  # float32 m, latest scan's binned, filled, smoothed height (debug)
LETHAL = "lethal"  # uint8: 0 free, 1 lethal, 255 unknown
VEGETATION = "vegetation"  # uint8: 1 candidate slope removed as vegetation, 0 not, 255 unknown
COST = "cost"  # int8 OccupancyGrid: -1 unknown, 0 free, 100 lethal (1..99 graded, optional)
# What a vehicle may do there (core.traverse); present when core.traverse.enabled.
HEADINGS_BLOCKED = "headings_blocked"  # uint16 bitmask: bit k set = heading 2 pi k / N blocked; 0xFFFF unknown
SPEED_LIMIT = "speed_limit"  # float32 m/s: the speed table at the cell's slope, 0 on lethal, NaN unknown
# What stands on the ground there (core.obstacles); present when core.obstacles.enabled.
OBSTACLE = "obstacle"  # uint8: 1 something taller than the obstacle height stands in the cell, 0 not, 255 unknown

#: Every layer a snapshot carries, in a stable order.
ALL = (
    SLOPE,
    SLOPE_DIR,
    SLOPE_VAR,
    SLOPE_DIR_VAR,
    ROUGHNESS,
    ROUGHNESS_VAR,
    ROUGHNESS_GRAD,
    HEIGHT,
    LETHAL,
    VEGETATION,
    COST,
    HEADINGS_BLOCKED,
    SPEED_LIMIT,
    OBSTACLE,
)

#: The layers of :data:`ALL` made only when ``core.traverse.enabled``.
TRAVERSE = (HEADINGS_BLOCKED, SPEED_LIMIT)
#: The layers of :data:`ALL` made only when ``core.obstacles.enabled``.
OBSTACLES = (OBSTACLE,)

#: The method's layers (docs/design.md, section "Layers"); the others are extensions.
CONTRACT = (SLOPE, SLOPE_DIR, SLOPE_VAR, ROUGHNESS, ROUGHNESS_GRAD, HEIGHT, LETHAL, VEGETATION, COST)

DTYPE: dict[str, np.dtype] = {name: np.dtype(np.float32) for name in ALL}
DTYPE.update({LETHAL: np.dtype(np.uint8), VEGETATION: np.dtype(np.uint8), COST: np.dtype(np.int8),
              HEADINGS_BLOCKED: np.dtype(np.uint16), OBSTACLE: np.dtype(np.uint8)})

# Unknown value per dtype; NaN for floats.
UNKNOWN_U8 = 255
UNKNOWN_U16 = 0xFFFF  # every heading blocked; the slope layer tells unknown from lethal
UNKNOWN_COST = -1
COST_FREE = 0
COST_LETHAL = 100
COST_GRADED_MAX = 99  # graded costs are 1..99, strictly below lethal


def unknown_value(name: str) -> float | int:
    """The value that marks an unknown cell in layer ``name``."""
    dtype = DTYPE[name]
    if dtype == np.uint8:
        return UNKNOWN_U8
    if dtype == np.uint16:
        return UNKNOWN_U16
    if dtype == np.int8:
        return UNKNOWN_COST
    return float("nan")


def is_known(name: str, array: np.ndarray) -> np.ndarray:
    """Boolean mask of the known cells of ``array``, a layer named ``name``."""
    dtype = DTYPE[name]
    if dtype == np.uint8:
        return array != UNKNOWN_U8
    if dtype == np.uint16:
        return array != UNKNOWN_U16
    if dtype == np.int8:
        return array != UNKNOWN_COST
    return np.isfinite(array)
