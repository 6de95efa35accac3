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


def _cpu_model() -> str:
    """The CPU's model name as the kernel reports it (``platform`` as a fallback)."""
    import platform

    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def environment() -> dict[str, object]:
    """On what a bench runs: the CPU, the cores this process may use, the versions of the numeric
    libraries and their thread settings. Printed above every run's table and written into its JSON,
    so that figures from another machine kind are never compared as if from this one.

    numba's threading layer is the one configured (``NUMBA_THREADING_LAYER``); none of the
    service's kernels runs numba's parallel loops, so none is started to ask which was picked.
    OpenCV's threads are reported as this process found them and as the suites set them (the
    service's default ``compute.threads``).
    """
    import os
    import platform

    import cv2
    import numpy as np

    try:
        affinity = sorted(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        affinity = list(range(os.cpu_count() or 1))
    env: dict[str, object] = {
        "cpu_model": _cpu_model(),
        "cpu_count": os.cpu_count(),
        "cpu_affinity": affinity,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "opencv": cv2.__version__,
        "opencv_threads_default": cv2.getNumThreads(),
    }
    try:
        from slopemap.config import ComputeSection

        env["opencv_threads_bench"] = ComputeSection().threads or env["opencv_threads_default"]
    except ImportError:  # pragma: no cover - the lab is installed with the service
        pass
    try:
        import numba
        from numba.core import config as numba_config
    except ImportError:
        env["numba"] = None
    else:
        env["numba"] = numba.__version__
        env["numba_threading_layer"] = numba_config.THREADING_LAYER
        env["numba_num_threads"] = numba_config.NUMBA_NUM_THREADS
    from importlib import metadata

    try:  # the raw-cloud suites' segmenter, by its distribution's version (not imported for this)
        env["pypatchworkpp"] = metadata.version("pypatchworkpp")
    except metadata.PackageNotFoundError:
        env["pypatchworkpp"] = None
    return env


def environment_lines(env: dict[str, object]) -> list[str]:
    """The header a bench prints: one ``key: value`` line per fact of :func:`environment`."""
    return [f"[env] {key}: {value}" for key, value in env.items()]
