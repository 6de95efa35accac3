"""Counters and update timings for the Status message. Thread-safe, no Zenoh."""

from __future__ import annotations

import collections
import threading

import numpy as np


class Counters:
    """Monotonic named counts (``clouds_received``, ``clouds_rejected_no_pose``, ...)."""

    #: always present in Status, even while zero
    BASE = (
        "clouds_received",
        "clouds_processed",
        "clouds_dropped_overload",
        "poses_received",
        "map_resets",
        "publications",
        "publications_skipped_rate_limit",
        "publish_errors",
        "queries",
        "queries_rejected",
    )

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._counts: dict[str, int] = dict.fromkeys(self.BASE, 0)
        self._by_source: dict[str, dict[str, int]] = {}

    def add(self, name: str, n: int = 1, source: str | None = None) -> None:
        """Count ``name``; with ``source``, in that cloud source's counts too."""
        with self._lock:
            self._counts[name] = self._counts.get(name, 0) + n
            if source is not None:
                counts = self._by_source.setdefault(source, {})
                counts[name] = counts.get(name, 0) + n

    def by_source(self) -> dict[str, dict[str, int]]:
        """source -> its counts (``clouds_processed``, ``clouds_rejected_<reason>``)."""
        with self._lock:
            return {s: dict(c) for s, c in self._by_source.items()}

    def get(self, name: str) -> int:
        with self._lock:
            return self._counts.get(name, 0)

    def snapshot(self) -> dict[str, int]:
        with self._lock:
            return dict(self._counts)


class UpdateTimes:
    """Wall time of map updates, ms: last, p50 and p95 over the recent ``window``, max since start."""

    def __init__(self, window: int = 200) -> None:
        self._lock = threading.Lock()
        self._recent: collections.deque[float] = collections.deque(maxlen=window)
        self._last: float | None = None
        self._max: float | None = None

    def add(self, ms: float) -> None:
        with self._lock:
            self._recent.append(ms)
            self._last = ms
            self._max = ms if self._max is None else max(self._max, ms)

    def summary(self) -> dict[str, float | None]:
        with self._lock:
            if not self._recent:
                return {"last": None, "p50": None, "p95": None, "max": None}
            values = np.fromiter(self._recent, dtype=np.float64)
            return {
                "last": float(self._last),  # type: ignore[arg-type]
                "p50": float(np.percentile(values, 50)),
                "p95": float(np.percentile(values, 95)),
                "max": float(self._max),  # type: ignore[arg-type]
            }
