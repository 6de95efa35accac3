"""Reading the slope map from Python: one ``get`` of ``{ns}/slope_map/latest``, typed.

>>> import zenoh
>>> from slopemap.client import latest
>>> session = zenoh.open(zenoh.Config())
>>> m = latest(session, "robot/slope_map/latest", layers=["slope", "headings_blocked", "speed_limit"])
>>> cell = m.world_to_cell(12.3, -4.0)
>>> m.allowed(cell, heading_rad=0.5), m.speed_limit(cell)

- :class:`~slopemap.client.map.SlopeMap`: the map as numpy arrays, with cell look-ups;
- :func:`~slopemap.client.query.latest`: the query, with :class:`ClientError` saying why it failed;
- :class:`~slopemap.client.status.StatusWatch`: the service's newest Status, and waiting until it
  shows clouds handled (the demo's vehicle and ``replay --publish --rate 0`` pace on it).

The demo's planner and the live view read the map through this package, as any user's code would.
"""

from slopemap.client.costmap import Costmap
from slopemap.client.map import ClientError, SlopeMap
from slopemap.client.query import latest

__all__ = ["ClientError", "Costmap", "SlopeMap", "latest"]
