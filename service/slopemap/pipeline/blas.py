"""How many threads numpy's BLAS (OpenBLAS) may use in this process: :func:`cap_blas_threads`.

Why: the points' rotations (``(N, 3) @ (3, 3)``: placing a cloud, levelling a raw one) go to
OpenBLAS, which by default runs one thread per core and spins them between calls. On a
128 x 1024 raw scan that doubled the CPU of an update for no gain in time (about 70 against
30 ms of CPU for 30-35 ms of wall time, measured on a 2-core host), taking the core
``compute.threads = 1`` means to leave to the rest of the vehicle, or to a segmentation worker.
Each output row of such a product is one short dot product, whatever the threads, so the bits are
the same with one thread or many.

OpenBLAS is found among the libraries this process has loaded (numpy's wheels bundle it, with a
``scipy_`` prefix and a ``64_`` suffix to its names); a BLAS without a known setter is left alone.
"""

from __future__ import annotations

import ctypes
import os

#: the setters tried in every loaded OpenBLAS, the bundled wheels' names first
_SETTERS = ("scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads", "openblas_set_num_threads64_",
            "openblas_set_num_threads")
_GETTERS = ("scipy_openblas_get_num_threads64_", "scipy_openblas_get_num_threads", "openblas_get_num_threads64_",
            "openblas_get_num_threads")


def _loaded_openblas() -> list[str]:
    """Paths of the OpenBLAS libraries this process has mapped (Linux); [] where it cannot tell."""
    try:
        with open(f"/proc/{os.getpid()}/maps", encoding="utf-8", errors="replace") as fh:
            fields = (line.split(maxsplit=5) for line in fh)
            paths = {f[5].strip() for f in fields if len(f) == 6}  # address, perms, offset, dev, inode, path
    except OSError:
        return []
    return sorted(p for p in paths if "openblas" in os.path.basename(p).lower() and ".so" in p)


def _first(lib: ctypes.CDLL, names: tuple[str, ...]):
    """The first of ``names`` that ``lib`` exports, None if none."""
    for name in names:
        fn = getattr(lib, name, None)
        if fn is not None:
            return fn
    return None


def cap_blas_threads(threads: int) -> list[int]:
    """Let numpy's BLAS use at most ``threads`` threads (0: leave it as it is); imports numpy.

    Returns: each OpenBLAS's thread count afterwards (empty: none found, or ``threads`` 0).
    """
    import numpy  # noqa: F401  (it loads its BLAS, which is what is capped)

    if threads <= 0:
        return []
    counts = []
    for path in _loaded_openblas():
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        setter, getter = _first(lib, _SETTERS), _first(lib, _GETTERS)
        if setter is None:
            continue
        setter.restype = None
        setter(ctypes.c_int(threads))
        if getter is not None:
            getter.restype = ctypes.c_int
            counts.append(int(getter()))
    return counts
