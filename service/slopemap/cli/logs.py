"""Process logging for the commands: one line per event on stderr."""

from __future__ import annotations

import logging
import sys

LOGGER_NAME = "slopemap"


def setup_logging(level: str) -> logging.Logger:
    """Log lines ``<time> <level> slopemap: <message>`` to stderr, at ``level``."""
    logger = logging.getLogger(LOGGER_NAME)
    logger.setLevel(level)
    if not any(getattr(h, "_slopemap", False) for h in logger.handlers):
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("%(asctime)s.%(msecs)03d %(levelname)s %(name)s: %(message)s",
                                               "%Y-%m-%dT%H:%M:%S"))
        handler._slopemap = True  # type: ignore[attr-defined]
        logger.addHandler(handler)
        logger.propagate = False
    return logger
