"""Watching a service's Status: the newest one, and waiting until it shows work done."""

from __future__ import annotations

import threading
import time
from typing import Any

import zenoh

from slopemap import wire


class StatusWatch:
    """Keeps the newest decoded Status of one service (Zenoh callback; only stores)."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self.latest: Any = None
        self.count = 0
        self.bad = 0
        self.bad_reason: str | None = None

    def __call__(self, sample: zenoh.Sample) -> None:
        try:
            status = wire.decode_status_msgpack(sample.payload.to_bytes())
        except wire.WireError as exc:
            with self._cond:
                self.bad += 1
                self.bad_reason = str(exc)
            return
        with self._cond:
            self.latest = status
            self.count += 1
            self._cond.notify_all()

    @staticmethod
    def handled(status: Any) -> int:
        """Clouds the service is done with: processed, rejected for any reason, or dropped."""
        if status is None:
            return 0
        c = status.counters
        return (c.get("clouds_processed", 0) + c.get("clouds_dropped_overload", 0)
                + sum(v for k, v in c.items() if k.startswith("clouds_rejected_")))

    def wait_handled(self, clouds: int, timeout: float, alive: Any = None, *, poses: int = 0) -> Any:
        """The first Status that shows ``clouds`` clouds handled and ``poses`` poses received, or
        None after ``timeout`` s. ``alive()`` (checked every 0.2 s) returning False ends the wait
        early with None."""
        return self._wait(lambda status: self._done(status, clouds, poses), timeout, alive)

    def wait_first(self, timeout: float, alive: Any = None) -> Any:
        """The first Status received (at once if one has been), or None as :meth:`wait_handled`."""
        return self._wait(lambda status: status is not None, timeout, alive)

    def _wait(self, done: Any, timeout: float, alive: Any) -> Any:
        deadline = time.monotonic() + timeout
        with self._cond:
            while not done(self.latest):
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(min(left, 0.2))
                if alive is not None and not alive():
                    return None
            return self.latest

    @classmethod
    def _done(cls, status: Any, clouds: int, poses: int) -> bool:
        if status is None:
            return clouds <= 0 and poses <= 0
        return cls.handled(status) >= clouds and status.counters.get("poses_received", 0) >= poses
