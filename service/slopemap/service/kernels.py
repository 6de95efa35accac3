"""The core's kernels made ready before the service says it is: compiled (or loaded from numba's
cache), or, when the compiled set cannot be had, the numpy set, which gives the same map bit for
bit at a higher cost per cloud. The service's "ready" line says which, and what it took; a fall
back to numpy is a warning of its own."""

from __future__ import annotations

import logging
import time

from slopemap.core.kernels import NUMPY
from slopemap.core.mapper import SlopeMapper


def warm_up(mapper: SlopeMapper, log: logging.Logger, *, raw_clouds: bool) -> str:
    """Prepare ``mapper.kernels``, with the raw-cloud kernels where the service has a raw source
    (``raw_clouds``); on any failure of a non-numpy set, switch ``mapper`` to
    :data:`~slopemap.core.kernels.NUMPY` (and warn). Returns what runs, for the log: the set's
    name, where its machine code came from, and the seconds it took."""
    started = time.monotonic()
    try:
        note = mapper.kernels.warm_up(raw_clouds=raw_clouds)
    except Exception as exc:  # a compiler or cache failure must not stop the map: numpy gives the same bits
        if mapper.kernels is NUMPY:
            raise
        log.warning("kernels: the %s set failed to build (%s: %s); the numpy set runs instead, the same map at a "
                    "higher cost per cloud (README, Measured numbers)", mapper.kernels.name, type(exc).__name__, exc)
        mapper.kernels = NUMPY
        return f"{NUMPY.name} (the compiled set failed)"
    return f"{mapper.kernels.name}, {note or 'ready'} in {time.monotonic() - started:.1f} s"
