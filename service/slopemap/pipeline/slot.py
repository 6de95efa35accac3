"""The hand-over from a Zenoh callback to the worker thread: a latest-only slot of raw samples."""

from __future__ import annotations

import dataclasses
import os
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


class SourceSlots:
    """One latest-only slot per cloud source; :meth:`take` hands out the waiting cloud of the source
    served least recently, the oldest-stamped first among sources never served.

    With several sensors on one slot, whichever published last would win and the others starve;
    with a slot each, a sensor's newer cloud replaces only its own older one (counted as dropped
    for that source). Taking the oldest stamp first is not enough under overload: two sensors
    firing together, the one stamped a little later loses every tie and every cloud; served in
    turn, each loses the same share. Thread-safe: ``put`` runs in Zenoh callbacks, ``take`` in the
    worker.
    """

    def __init__(self) -> None:
        self._cond = threading.Condition(threading.Lock())
        self._waiting: dict[str, tuple[int, Any]] = {}  # source -> (stamp_ns, item)
        self._taken: dict[str, int] = {}  # source -> the number of the take that last served it
        self._takes = 0
        self._doorbell: int | None = None  # a non-blocking pipe's write end, rung by every put
        self.received: dict[str, int] = {}
        self.dropped: dict[str, int] = {}

    def _count(self, table: dict[str, int], source: str) -> None:
        table[source] = table.get(source, 0) + 1

    def put(self, source: str, item: Any, stamp_ns: int) -> bool:
        """Store ``item`` for ``source``; True when that source's earlier, untaken item was dropped."""
        with self._cond:
            dropped = source in self._waiting
            self._waiting[source] = (stamp_ns, item)
            self._count(self.received, source)
            self.dropped.setdefault(source, 0)
            if dropped:
                self._count(self.dropped, source)
            self._cond.notify()
        self._ring()
        return dropped

    def _ring(self) -> None:
        fd = self._doorbell
        if fd is not None:
            try:
                os.write(fd, b"\0")
            except OSError:  # full (BlockingIOError): it is already rung; closed: nobody listens
                pass

    def ring_on_put(self, fd: int | None) -> None:
        """Write a byte to ``fd`` (a non-blocking pipe) on every :meth:`put`, so that a taker that
        waits on other descriptors too (the segmentation workers' answers) wakes for a new item."""
        self._doorbell = fd

    def refuse(self, source: str) -> None:
        """Count an item of ``source`` that was received but refused before it reached its slot."""
        with self._cond:
            self._count(self.received, source)
            self.dropped.setdefault(source, 0)

    def take(self, timeout: float | None = None, skip: frozenset[str] = frozenset()) -> tuple[str, Any] | None:
        """``(source, item)`` of the waiting item of the source served least recently (of the
        oldest-stamped among those never served), waiting up to ``timeout`` s; None if none. The
        sources in ``skip`` are passed over (their items stay, and a newer one still drops them)."""
        with self._cond:
            def ready() -> list[str]:
                return [s for s in self._waiting if s not in skip]

            if not ready() and not self._cond.wait_for(lambda: bool(ready()), timeout):
                return None
            source = min(ready(), key=lambda s: (self._taken.get(s, -1), self._waiting[s][0], s))
            _, item = self._waiting.pop(source)
            self._takes += 1
            self._taken[source] = self._takes
            return source, item

    def totals(self) -> tuple[int, int]:
        """``(received, dropped)`` over every source."""
        with self._cond:
            return sum(self.received.values()), sum(self.dropped.values())

    def counts(self) -> dict[str, tuple[int, int]]:
        """source -> ``(received, dropped)``."""
        with self._cond:
            return {s: (n, self.dropped.get(s, 0)) for s, n in self.received.items()}

    def wake(self) -> None:
        """Wake the taker (the service is stopping), whichever way it waits."""
        with self._cond:
            self._cond.notify_all()
        self._ring()
