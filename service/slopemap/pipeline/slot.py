"""The hand-over from a Zenoh callback to the worker thread: a latest-only slot of raw samples."""

from __future__ import annotations

import dataclasses
import threading
from typing import Any


class LatestSlot:
    """Holds at most one item; ``put`` replaces an untaken item and counts it as dropped.

    A ring of one, like ``zenoh.handlers.RingChannel(1)``, but one that knows exactly how many
    samples it overwrote, which the Status counters need. ``put`` never blocks for long (a lock
    held for a few instructions), so it is safe in a Zenoh callback.
    """

    def __init__(self) -> None:
        self._cond = threading.Condition(threading.Lock())
        self._item: Any = None
        self._has = False
        self.received = 0
        self.dropped = 0

    def put(self, item: Any) -> bool:
        """Store ``item``; True when an earlier, untaken item was dropped for it."""
        with self._cond:
            dropped = self._has
            self._item, self._has = item, True
            self.received += 1
            if dropped:
                self.dropped += 1
            self._cond.notify()
        return dropped

    def refuse(self) -> None:
        """Count an item that was received but refused before it reached the slot."""
        with self._cond:
            self.received += 1

    def take(self, timeout: float | None = None) -> Any:
        """The newest item, waiting up to ``timeout`` s; None if there was none."""
        with self._cond:
            if not self._has and not self._cond.wait_for(lambda: self._has, timeout):
                return None
            item, self._item, self._has = self._item, None, False
            return item

    def wake(self) -> None:
        with self._cond:
            self._cond.notify_all()


@dataclasses.dataclass(frozen=True)
class RawSample:
    """What a callback hands over: the payload bytes, the Zenoh encoding and the arrival time."""

    payload: bytes
    encoding: str | None
    received_ns: int  # time.perf_counter_ns() at arrival
