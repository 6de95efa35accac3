"""Timing helpers and the result record shared by all benchmarks."""

from __future__ import annotations

import dataclasses
import gc
import statistics
import time
from collections.abc import Callable


@dataclasses.dataclass
class Result:
    """One benchmark figure.

    Attributes:
        name: what was measured, e.g. ``core.update[100k pts, 167x167]``.
        median_ms: median wall time per call, ms (None for non-timing figures).
        p95_ms: 95th percentile, ms.
        baseline: name of the same-run baseline the ratio refers to.
        ratio: median_ms / baseline's median_ms.
        target: the issue's target, as text, for the reader.
        extra: other figures (memory, counts), printed as ``key=value``.
    """

    name: str
    median_ms: float | None = None
    p95_ms: float | None = None
    baseline: str | None = None
    ratio: float | None = None
    target: str = ""
    extra: dict[str, float | int | str] = dataclasses.field(default_factory=dict)


def time_call(fn: Callable[[], object], *, repeats: int, warmup: int = 2) -> tuple[float, float]:
    """Median and p95 wall time of ``fn()`` over ``repeats`` calls, ms. GC is paused while timing."""
    for _ in range(warmup):
        fn()
    samples = []
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        for _ in range(repeats):
            t0 = time.perf_counter_ns()
            fn()
            samples.append((time.perf_counter_ns() - t0) / 1e6)
    finally:
        if gc_was_enabled:
            gc.enable()
    samples.sort()
    return statistics.median(samples), samples[min(len(samples) - 1, int(0.95 * len(samples)))]


def time_interleaved(fns: dict[str, Callable[[], object]], *, repeats: int, warmup: int = 2) -> dict[str, list[float]]:
    """Wall times, ms, of several functions called in turn, ``repeats`` rounds.

    Interleaving puts every function under the same background load, so ratios between them
    hold on a shared, noisy machine where back-to-back medians drift apart.
    """
    for fn in fns.values():
        for _ in range(warmup):
            fn()
    samples: dict[str, list[float]] = {name: [] for name in fns}
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        for _ in range(repeats):
            for name, fn in fns.items():
                t0 = time.perf_counter_ns()
                fn()
                samples[name].append((time.perf_counter_ns() - t0) / 1e6)
    finally:
        if gc_was_enabled:
            gc.enable()
    return samples


def summarise(name: str, samples: list[float], *, target: str = "", baseline: Result | None = None,
              **extra: float | int | str) -> Result:
    """A :class:`Result` from raw samples, ms, with the ratio of medians to ``baseline``."""
    ordered = sorted(samples)
    median = statistics.median(ordered)
    p95 = ordered[min(len(ordered) - 1, int(0.95 * len(ordered)))]
    ratio = median / baseline.median_ms if baseline is not None and baseline.median_ms else None
    return Result(name, median, p95, baseline.name if baseline else None, ratio, target, dict(extra))


def timed(name: str, fn: Callable[[], object], *, repeats: int, target: str = "",
          baseline: Result | None = None, **extra: float | int | str) -> Result:
    """Time ``fn`` and return a :class:`Result`, with the ratio to ``baseline`` when given."""
    median, p95 = time_call(fn, repeats=repeats)
    ratio = median / baseline.median_ms if baseline is not None and baseline.median_ms else None
    return Result(name, median, p95, baseline.name if baseline else None, ratio, target, dict(extra))
