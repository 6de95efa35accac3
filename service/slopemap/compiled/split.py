"""Running a compiled kernel over parts of a grid on several threads.

The kernels are numba ``nogil`` functions that take their part's bounds as arguments; each part
writes only its own cells and reads only what no part writes, so the result is the one-part
result to the bit, however many parts run and in whatever order. The calling thread runs the
first part itself and a small pool (one per thread count, made on first use) the others.

Small grids stay on one thread: below :data:`MIN_CELLS` the hand-off costs more than the half
of the loop it saves (README, "Measured numbers").
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor

#: Cells of a grid from which the kernels split their loops over threads.
MIN_CELLS = 250_000

_pools: dict[int, ThreadPoolExecutor] = {}
_pools_lock = threading.Lock()


def bounds(total: int, parts: int) -> list[tuple[int, int]]:
    """``parts`` consecutive ``(start, stop)`` ranges covering ``range(total)``, as even as they
    come (the first ones one longer); fewer when ``total`` is smaller, one ``(0, 0)`` when 0."""
    parts = max(1, min(parts, total))
    step, extra = divmod(total, parts)
    out, start = [], 0
    for k in range(parts):
        stop = start + step + (k < extra)
        out.append((start, stop))
        start = stop
    return out


@dataclasses.dataclass(frozen=True)
class Threads:
    """How many threads a kernel's loop may split over, and from what size of grid.

    Attributes:
        count: threads (1: the loop runs whole on the calling thread).
        min_cells: cells of a grid from which the loop splits.
    """

    count: int = 1
    min_cells: int = MIN_CELLS

    def ranges(self, total: int, cells: int) -> list[tuple[int, int]]:
        """:func:`bounds` of ``total`` (rows, columns or cells) for a grid of ``cells`` cells: one
        range per thread on a large grid, else the whole."""
        return bounds(total, self.count if self.count > 1 and cells >= self.min_cells else 1)


#: The loops whole, on the calling thread.
ONE = Threads()


def _pool(workers: int) -> ThreadPoolExecutor:
    with _pools_lock:
        pool = _pools.get(workers)
        if pool is None:
            pool = _pools[workers] = ThreadPoolExecutor(workers, thread_name_prefix="slopemap-kernels")
        return pool


def run(kernel: Callable, args: Sequence[tuple]) -> list:
    """``kernel(*a)`` for each ``a`` of ``args``, the first on this thread and the rest on the
    pool at once; their results in ``args``' order. An error of any part is raised after all
    parts have ended, so no part still writes into arrays the caller reuses."""
    if len(args) == 1:
        return [kernel(*args[0])]
    futures = [_pool(len(args) - 1).submit(kernel, *a) for a in args[1:]]
    try:
        first = kernel(*args[0])
    finally:
        for f in futures:
            f.exception()  # waits
    return [first] + [f.result() for f in futures]
