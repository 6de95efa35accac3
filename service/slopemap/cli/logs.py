"""Process logging for the commands: one line per event on stderr."""

from __future__ import annotations

import logging
import sys

LOGGER_NAME = "slopemap"


class _StderrHandler(logging.StreamHandler):  # type: ignore[type-arg]
    """A stream handler on whatever ``sys.stderr`` is when a line is logged (not when it was made), so
    commands run one after another in one process (the tests) each log where their stderr is."""

    def __init__(self) -> None:
        super().__init__(sys.stderr)

    @property  # type: ignore[override]
    def stream(self) -> object:
        return sys.stderr

    @stream.setter
    def stream(self, _value: object) -> None:
        pass


#: ``2026-01-01T12:00:00.123 WARNING slopemap.view: message``: every command's log line.
LOG_FORMAT = "%(asctime)s.%(msecs)03d %(levelname)s %(name)s: %(message)s"
LOG_DATE_FORMAT = "%Y-%m-%dT%H:%M:%S"


def setup_logging(level: str, *others: str) -> logging.Logger:
    """Log lines ``<time> <level> <logger>: <message>`` (:data:`LOG_FORMAT`) to stderr, at ``level``,
    from the ``slopemap`` loggers and those named in ``others`` (a library's, e.g. ``"foxglove"``,
    so that its lines read like the service's)."""
    for name in (LOGGER_NAME, *others):
        logger = logging.getLogger(name)
        logger.setLevel(level)
        if not any(getattr(h, "_slopemap", False) for h in logger.handlers):
            handler = _StderrHandler()
            handler.setFormatter(logging.Formatter(LOG_FORMAT, LOG_DATE_FORMAT))
            handler._slopemap = True  # type: ignore[attr-defined]
            logger.addHandler(handler)
            logger.propagate = False
    return logging.getLogger(LOGGER_NAME)
