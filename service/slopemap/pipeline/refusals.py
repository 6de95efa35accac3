""":class:`Refusals`: every refused pose or cloud counted by reason, told once a period, kept as the last error."""

from __future__ import annotations

import logging

from slopemap import wire
from slopemap.pipeline.counters import Counters
from slopemap.pipeline.ratelimit import RateLimiter
from slopemap.pipeline.sources import CloudInput


def _from(source: CloudInput | None) -> str:
    return "" if source is None else f" from {source.name}"


class Refusals:
    """Counts refusals under ``poses_rejected_<reason>`` / ``clouds_rejected_<reason>`` (a cloud's for
    its source too), warns through a rate limiter (one line per reason and ``rate_limit_s``) and
    keeps the newest text as :attr:`last_error` (Status shows it).

    Args:
        counters: where refusals are counted.
        logger: where they are told.
        rate_limit_s: the least time between two warnings of one reason, s (``log.rate_limit_s``).
    """

    def __init__(self, counters: Counters, logger: logging.Logger, rate_limit_s: float) -> None:
        self._counters = counters
        self._log = logger
        self._limited = RateLimiter(logger, rate_limit_s)
        self.last_error: str | None = None

    def pose(self, exc: wire.WireError) -> None:
        """A pose refused for ``exc.reason``."""
        self._counters.add(f"poses_rejected_{exc.reason}")
        self._tell(f"pose_{exc.reason}", f"pose rejected: {exc}")

    def cloud(self, exc: wire.WireError, source: CloudInput | None = None) -> None:
        """A cloud (from ``source``, None: unnamed) refused for ``exc.reason``."""
        self._counters.add(f"clouds_rejected_{exc.reason}", source=None if source is None else source.name)
        self._tell(f"cloud_{exc.reason}", f"cloud rejected{_from(source)}: {exc}")

    def internal(self, exc: Exception, source: CloudInput | None = None) -> None:
        """A cloud the pipeline failed on (a bug, not the input's fault): counted as ``internal_error``
        and logged with its traceback, every time. Call it from the ``except`` block."""
        self._counters.add("clouds_rejected_internal_error", source=None if source is None else source.name)
        self.last_error = f"internal_error: {type(exc).__name__}: {exc}"
        self._log.exception("cloud processing failed")

    def note(self, text: str) -> None:
        """Keep ``text`` as the last error, untold: its caller counted the refusal."""
        self.last_error = text

    def _tell(self, key: str, text: str) -> None:
        self.last_error = text
        self._limited.warning(key, "%s", text)
