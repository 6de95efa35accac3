"""Warnings about bad input, rate-limited per reason, so a flood of junk cannot flood the log."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable


class RateLimiter:
    """At most one log line per key every ``period_s``; tells how many were suppressed.

    Args:
        logger: where lines go.
        period_s: minimum time between two lines of one key (0: no limit).
        clock: monotonic seconds (injectable for tests).
    """

    def __init__(self, logger: logging.Logger, period_s: float, clock: Callable[[], float] = time.monotonic) -> None:
        self._logger = logger
        self._period = period_s
        self._clock = clock
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}
        self._lock = threading.Lock()

    def log(self, level: int, key: str, message: str, *args: object) -> bool:
        """Log ``message % args`` unless ``key`` was logged less than ``period_s`` ago; True if logged."""
        now = self._clock()
        with self._lock:
            last = self._last.get(key)
            if last is not None and now - last < self._period:
                self._suppressed[key] = self._suppressed.get(key, 0) + 1
                return False
            self._last[key] = now
            suppressed = self._suppressed.pop(key, 0)
        if suppressed:
            message += f" (and {suppressed} more like it in the last {self._period:g} s)"
        self._logger.log(level, message, *args)
        return True

    def warning(self, key: str, message: str, *args: object) -> bool:
        return self.log(logging.WARNING, key, message, *args)
