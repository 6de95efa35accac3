"""Running a compiled kernel over parts of a grid on several threads.

The kernels are numba ``nogil`` functions that take their part's bounds as arguments; each part
writes only its own cells and reads only what no part writes, so the result is the one-part
result to the bit, however many parts run, on which thread and in whatever order. The calling
thread and a small pool (one per thread count, made on first use) take the parts in turn.

Small grids stay on one thread: below :data:`MIN_CELLS` the hand-off costs more than the part
of the loop it saves (README, "Measured numbers").
"""

from __future__ import annotations

import dataclasses
import itertools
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

    def ranges(self, total: int, cells: int, per_thread: int = 1) -> list[tuple[int, int]]:
        """:func:`bounds` of ``total`` (rows, columns or cells) for a grid of ``cells`` cells:
        ``per_thread`` ranges per thread on a large grid (more, smaller parts even out threads
        that start late or run slow), else the whole."""
        return bounds(total, self.count * per_thread if self.count > 1 and cells >= self.min_cells else 1)

    def run(self, kernel: Callable, args: Sequence[tuple]) -> list:
        """:func:`run` on this many threads at most."""
        return run(kernel, args, self.count)


#: The loops whole, on the calling thread.
ONE = Threads()


def _pool(workers: int) -> ThreadPoolExecutor:
    with _pools_lock:
        pool = _pools.get(workers)
        if pool is None:
            pool = _pools[workers] = ThreadPoolExecutor(workers, thread_name_prefix="slopemap-kernels")
        return pool


def run(kernel: Callable, args: Sequence[tuple], threads: int) -> list:
    """``kernel(*a)`` for each ``a`` of ``args`` on this thread and ``threads - 1`` threads of
    the pool at most, each taking the next part not yet taken: on a shared machine a pool thread
    that starts late leaves its parts to the others rather than holding them up. Returns the
    results in ``args``' order. An error of any part is raised after all running parts have
    ended, so no part still writes into arrays the caller reuses."""
    if len(args) == 1:
        return [kernel(*args[0])]
    results: list = [None] * len(args)
    errors: list[BaseException] = []
    taken = itertools.count()  # next() on it is atomic under the GIL

    def take() -> None:
        for k in iter(taken.__next__, None):
            if k >= len(args) or errors:
                return
            try:
                results[k] = kernel(*args[k])
            except BaseException as exc:  # raised on the calling thread, once every part has ended
                errors.append(exc)
                return

    helpers = [_pool(threads - 1).submit(take) for _ in range(min(threads, len(args)) - 1)]
    take()
    for h in helpers:  # every part is taken: one still queued (the pool busy elsewhere) has none left
        if not h.cancel():
            h.result()
    if errors:
        raise errors[0]
    return results
