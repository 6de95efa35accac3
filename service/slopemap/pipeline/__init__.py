"""The service's data path without Zenoh: raw samples in, map snapshots out.

- :mod:`~slopemap.pipeline.slot`: the latest-only hand-over from a callback to the worker;
- :mod:`~slopemap.pipeline.pipeline`: decode, pose buffer, placement in the map frame, core update;
- :mod:`~slopemap.pipeline.counters`: the counts and update times that Status reports;
- :mod:`~slopemap.pipeline.ratelimit`: warnings about bad input, at most one per reason and period;
- :mod:`~slopemap.pipeline.stale`: the view of a map nobody has updated for a while.

The Zenoh service and the offline replay both drive it; it never imports Zenoh.
"""

from slopemap.pipeline.counters import Counters, UpdateTimes
from slopemap.pipeline.errors import Rejected
from slopemap.pipeline.pipeline import Pipeline
from slopemap.pipeline.ratelimit import RateLimiter
from slopemap.pipeline.slot import LatestSlot, RawSample, SourceSlots
from slopemap.pipeline.sources import Source, SourceStats, sources_of
from slopemap.pipeline.stale import STALE_UNKNOWN_LAYERS, stale_view

__all__ = ["STALE_UNKNOWN_LAYERS", "Counters", "LatestSlot", "Pipeline", "RawSample", "RateLimiter", "Rejected",
           "Source", "SourceSlots", "SourceStats", "sources_of",
           "UpdateTimes", "stale_view"]
