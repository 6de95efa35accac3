"""The service's data path without Zenoh: raw samples in, map snapshots out.

- :mod:`~slopemap.pipeline.slot`: the latest-only hand-over from a callback to the worker;
- :mod:`~slopemap.pipeline.pipeline`: one cloud in, a snapshot or a counted refusal out, from the pieces:
- :mod:`~slopemap.pipeline.decode`: pose bytes to a usable pose; a cloud's cheap checks before the slot;
- :mod:`~slopemap.pipeline.poses`: the pose buffer both threads share, and the wait for a late pose;
- :mod:`~slopemap.pipeline.pose_wait`: how long that wait is;
- :mod:`~slopemap.pipeline.resets`: when a pose or a cloud resets the map;
- :mod:`~slopemap.pipeline.placement`: the frame a cloud is in, and its points in the map frame;
- :mod:`~slopemap.pipeline.raw`: the ground (and obstacles) of raw clouds, segmented;
- :mod:`~slopemap.pipeline.refusals`: refusals counted by reason, told once a period, the last error;
- :mod:`~slopemap.pipeline.sources`: the cloud sources, resolved (:class:`CloudInput`), and their rates;
- :mod:`~slopemap.pipeline.counters`: the counts and update times that Status reports;
- :mod:`~slopemap.pipeline.ratelimit`: warnings about bad input, at most one per reason and period;
- :mod:`~slopemap.pipeline.stale`: the view of a map nobody has updated for a while.

The Zenoh service and the offline replay both drive it; it never imports Zenoh.
"""

from slopemap.pipeline.counters import Counters, UpdateTimes
from slopemap.pipeline.errors import Rejected
from slopemap.pipeline.pipeline import Latest, Pipeline
from slopemap.pipeline.poses import PoseTrack
from slopemap.pipeline.ratelimit import RateLimiter
from slopemap.pipeline.slot import LatestSlot, RawSample, SourceSlots
from slopemap.pipeline.sources import CloudInput, SourceStats, sources_of
from slopemap.pipeline.stale import STALE_UNKNOWN_LAYERS, stale_view

__all__ = ["STALE_UNKNOWN_LAYERS", "CloudInput", "Counters", "Latest", "LatestSlot", "Pipeline", "PoseTrack",
           "RawSample", "RateLimiter", "Rejected", "SourceSlots", "SourceStats", "sources_of",
           "UpdateTimes", "stale_view"]
