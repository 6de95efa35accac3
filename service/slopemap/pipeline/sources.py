"""The cloud sources (``input.clouds``): each a name, a key or key expression, and how to read it.

A source whose key has a wildcard (``robot/lidar/*``) stands for every distinct key that matches
it: :meth:`CloudInput.for_key` makes the concrete source of one, so each sensor on the expression
gets its own slot and counters.
"""

from __future__ import annotations

import collections
import dataclasses
import threading

from slopemap.config import ServiceConfig
from slopemap.core.pose import Pose


@dataclasses.dataclass(frozen=True)
class CloudInput:
    """One cloud source, resolved (a configured :class:`~slopemap.config.schema.CloudSource`, or the one
    on ``keys.cloud``).

    Attributes:
        name: its name in Status.
        key: the resolved Zenoh key, or key expression when ``wildcard``.
        kind: ``"ground"`` (the cloud is ground already) or ``"raw"`` (segmented here).
        frame: frame_id to read its clouds in (None: the cloud's own).
        extrinsic: the sensor's pose in the vehicle frame (None: ``input.extrinsics`` by frame).
        wildcard: the key is an expression standing for several sensors.
        topic: the ROS 2 topic its clouds are recorded on, when configured (a bag's replay reads it).
        deskew: move each point by the sensor's motion to its own time (None: when the cloud has times).
    """

    name: str
    key: str
    kind: str = "ground"
    frame: str | None = None
    extrinsic: Pose | None = None
    wildcard: bool = False
    topic: str | None = None
    deskew: bool | None = None

    def for_key(self, key: str) -> CloudInput:
        """The concrete source of ``key`` (one that matched this source's expression)."""
        if not self.wildcard:
            return self
        name = key if self.name == self.key else f"{self.name}:{key}"
        return dataclasses.replace(self, name=name, key=key, wildcard=False)


def sources_of(cfg: ServiceConfig) -> list[CloudInput]:
    """The configured sources, resolved: ``input.clouds``, or one source on ``keys.cloud``."""
    keys = cfg.keys.resolved()
    if not cfg.input.clouds:
        return [CloudInput(name=keys["cloud"], key=keys["cloud"])]
    out = []
    for c in cfg.input.clouds:
        key = c.key.format(ns=cfg.keys.ns)
        e = c.extrinsic
        out.append(CloudInput(name=c.name or key, key=key, kind=c.kind, frame=c.frame, wildcard=c.wildcard,
                              extrinsic=None if e is None else Pose(0, tuple(e.translation), tuple(e.rotation)),
                              topic=None if c.topic is None else c.topic.format(ns=cfg.keys.ns), deskew=c.deskew))
    return out


class SourceStats:
    """Per-source stamps and arrival rate (thread-safe): the newest stamp, when it came, and the
    rate over the last few arrivals."""

    def __init__(self, window: int = 20) -> None:
        self._lock = threading.Lock()
        self._arrivals: dict[str, collections.deque[int]] = {}
        self._last_stamp: dict[str, int] = {}
        self._window = window

    def arrived(self, source: str, wall_ns: int, stamp_ns: int | None) -> None:
        with self._lock:
            self._arrivals.setdefault(source, collections.deque(maxlen=self._window)).append(wall_ns)
            if stamp_ns is not None:
                self._last_stamp[source] = max(stamp_ns, self._last_stamp.get(source, stamp_ns))

    def summary(self, source: str, now_ns: int) -> tuple[int | None, float | None, float | None]:
        """``(last_stamp_ns, age_s since the last arrival, rate_hz)``; None where not known yet."""
        with self._lock:
            arrivals = self._arrivals.get(source)
            if not arrivals:
                return self._last_stamp.get(source), None, None
            age = max(0.0, (now_ns - arrivals[-1]) / 1e9)
            span = (arrivals[-1] - arrivals[0]) / 1e9
            rate = (len(arrivals) - 1) / span if len(arrivals) > 1 and span > 0 else None
            return self._last_stamp.get(source), age, rate
