"""The slope-mapping method, pure: numpy and OpenCV only.

No Zenoh, msgpack, clocks, threads or logging here. Inputs are arrays and a pose;
the output of an update is an immutable :class:`~slopemap.core.mapper.MapSnapshot`.
"""

from slopemap.core import layers
from slopemap.core.mapper import SlopeMapper
from slopemap.core.snapshot import MapSnapshot, UpdateStats
from slopemap.core.params import CoreParams
from slopemap.core.pose import Pose

__all__ = ["CoreParams", "MapSnapshot", "Pose", "SlopeMapper", "UpdateStats", "layers"]
