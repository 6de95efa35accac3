"""The core's binning, hole fill and fusion steps compiled with numba: the same bits as the numpy
reference, in a fraction of its time at high resolution (README, "Measured numbers").

The core stays numpy and OpenCV only; this package plugs into it as a
:class:`slopemap.core.kernels.Kernels` pair (``compute.kernels = "compiled"``, the default).
numba compiles on first use and caches the machine code on disk where :mod:`.cache` found it can
write (:data:`.cache.CHOICE`); :func:`warm_up` compiles, or loads, before a service says it is
ready, and never fails because the cache cannot be written.
"""

from __future__ import annotations

from slopemap.compiled import binning, cache, fill, fusion
from slopemap.core.kernels import Kernels

_MODULES = (binning, fill, fusion)


def _dispatchers() -> list:
    return [v for m in _MODULES for v in vars(m).values() if hasattr(v, "stats") and hasattr(v, "py_func")]


def _warm_all() -> None:
    for module in _MODULES:
        module.warm_up()


def warm_up() -> str:
    """Compile, or load from the cache, every specialisation a service uses; one sentence for the
    log: where the machine code came from. A cache whose disk fails (full) is dropped, and the
    kernels compile in memory."""
    try:
        _warm_all()
    except OSError as exc:
        cache.disable_disk_cache(_dispatchers())
        _warm_all()
        return f"compiled in memory: writing the cache failed ({exc.strerror or exc})"
    hits = sum(sum(d.stats.cache_hits.values()) for d in _dispatchers())
    misses = sum(sum(d.stats.cache_misses.values()) for d in _dispatchers())
    if not cache.CHOICE.on_disk:
        return f"compiled in memory ({cache.CHOICE.reason})"
    if hits and not misses:
        return f"loaded from the cache ({cache.CHOICE.reason})"
    return f"compiled{' in part' if hits else ''} and cached ({cache.CHOICE.reason})"


KERNELS = Kernels("compiled", binning.bin_points, fill.fill_holes, fusion.update_vector, fusion.update_scalar,
                  warm_up)


__all__ = ["KERNELS", "warm_up"]
