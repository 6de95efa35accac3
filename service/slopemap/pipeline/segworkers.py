""":class:`SegmentationWorkers`: raw clouds segmented in worker processes (``compute.segmentation_workers``).

Why processes: Patchwork++'s binding holds the GIL, so two threads segment no faster than one.
Each raw source is given to one worker for good (Patchwork++ keeps state between clouds, and the
worker keeps each source's segmenter as :class:`~slopemap.pipeline.raw.RawGround` would), and a
worker has at most one cloud at a time: the levelled points go into memory it shares with the
service (:class:`Exchange`), a short message down its pipe says so, and the masks come back the
same way (:class:`~slopemap.pipeline.raw.Split`), made by :func:`~slopemap.pipeline.raw.split_of` as the
worker thread would make them, so the bits are the same.

A worker dies with the service: it ends at its pipe's end of file, and on Linux the kernel kills
it when its parent dies (``PR_SET_PDEATHSIG``), even mid-cloud. A worker that ends or stops
answering is replaced; its cloud and those of its sources until the new one is ready are refused
as ``segmentation_worker_down`` (counted, the service goes on).
"""

from __future__ import annotations

import collections
import contextlib
import ctypes
import logging
import mmap
import multiprocessing
import os
import signal
import sys
import tempfile
import time
from multiprocessing import reduction
from multiprocessing.connection import Connection, wait
from typing import Any

import numpy as np

from slopemap.pipeline.blas import cap_blas_threads
from slopemap.pipeline.counters import Counters
from slopemap.pipeline.errors import Rejected
from slopemap.pipeline.raw import Levelled, Split, split_of
from slopemap.segment.params import SegmentationParams

#: How long a worker may take to answer one cloud before it is taken for hung and replaced, s.
ANSWER_TIMEOUT_S = 10.0
#: How long :meth:`SegmentationWorkers.start` waits for every worker to be ready, s (spawned
#: interpreters import numpy, numba and Patchwork++, and load the compiled loops from numba's cache).
READY_TIMEOUT_S = 120.0
_PR_SET_PDEATHSIG = 1


def _die_with_parent(parent_pid: int) -> None:
    """Ask the kernel to kill this process when its parent dies (Linux); exit if it already has.

    The kernel sends it when the *thread* that started the worker ends: the first workers are
    started by the service's main thread, replacements by its worker thread, and both last as
    long as the service."""
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):
            pass  # the pipe's end of file still ends the worker, once its cloud is done
    if os.getppid() != parent_pid:  # the parent died before the request was made
        os._exit(0)


def _warm_cloud() -> np.ndarray:
    """float32 ``(N, 3)``, m: a small ring scan of flat ground 1.8 m below, with a box on it, levelled."""
    elev = np.radians(np.linspace(-25.0, -1.0, 16))[:, None]
    az = np.radians(np.arange(0.0, 360.0, 2.0))[None, :]
    d = np.stack(np.broadcast_arrays(np.cos(elev) * np.cos(az), np.cos(elev) * np.sin(az), np.sin(elev)), -1)
    p = d.reshape(-1, 3) * (1.8 / -d.reshape(-1, 3)[:, 2])[:, None]
    box = (p[:, 0] > 3.0) & (p[:, 0] < 6.0) & (np.abs(p[:, 1]) < 1.0)
    p[box, 2] = -0.3
    return np.ascontiguousarray(p, np.float32)


class Exchange:
    """The memory a worker and the service share for one cloud at a time: the levelled points
    (float32 ``(n, 3)``, m, at offset 0), then the ground mask and the obstacle mask (bool ``(n,)``
    each). A file in memory (``memfd``) mapped by both; the service makes a larger one when a cloud
    does not fit and hands its descriptor down the socket.

    Why: through the pipe, 1.5 MB of points went in 64 kB pieces, each a hand-over between the two
    processes; on a loaded host every one waited for a time slice, which cost tens of ms a cloud.
    """

    #: bytes per point: 3 float32 coordinates and two one-byte masks
    BYTES_PER_POINT = 14

    def __init__(self, fd: int, size_bytes: int) -> None:
        self.size_bytes = size_bytes
        self.map = mmap.mmap(fd, size_bytes)
        os.close(fd)  # the mapping keeps the memory; the descriptor is no longer needed

    @classmethod
    def create(cls, n_points: int) -> tuple[Exchange, int]:
        """A new exchange for at least ``n_points`` (half as much again, to grow seldom), and a
        descriptor of its memory for the worker (the caller closes it once sent)."""
        size = max(1 << 20, int(n_points * 1.5) * cls.BYTES_PER_POINT)
        try:
            fd = os.memfd_create("slopemap-segmentation", 0)
        except (AttributeError, OSError):  # no memfd (not Linux): an unlinked temporary file does the same
            with tempfile.TemporaryFile() as fh:
                fd = os.dup(fh.fileno())
        os.ftruncate(fd, size)
        return cls(os.dup(fd), size), fd

    def fits(self, n_points: int) -> bool:
        return n_points * self.BYTES_PER_POINT <= self.size_bytes

    def points(self, n: int) -> np.ndarray:
        """float32 ``(n, 3)`` view of the points."""
        return np.frombuffer(self.map, np.float32, 3 * n, 0).reshape(n, 3)

    def mask(self, n: int, which: int) -> np.ndarray:
        """bool ``(n,)`` view of the ground (``which`` 0) or obstacle (1) mask."""
        return np.frombuffer(self.map, np.bool_, n, 12 * n + which * n)

    def close(self) -> None:
        try:
            self.map.close()
        except BufferError:  # a view outlived its cloud: the memory goes with the last of them
            pass


def _serve(conn: Connection, params: SegmentationParams, obstacles: bool, parent_pid: int) -> None:
    """A worker's life: warm up, say ready, then segment each cloud it is given until the pipe ends.

    Messages in: ``("exchange", size_bytes)`` followed by the memory's descriptor, or
    ``("cloud", source, height_m, n)`` with the points in the exchange. Answers:
    ``("split", refined_off, has_obstacle)`` with the masks in the exchange, or ``("error", text)``."""
    _die_with_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a terminal's Ctrl-C is the service's to handle
    # One process, one core: the service and the other workers have the rest. OpenCV (the
    # refinement's morphology) and OpenBLAS would otherwise each run, and spin, a thread per core.
    import cv2

    cv2.setNumThreads(1)
    cap_blas_threads(1)
    from slopemap.segment import make_segmenter

    # A throwaway segmenter: the sources' own must start from a clean Patchwork++ state, as in the
    # worker thread, while the binding and the compiled loops load before the service is ready.
    split_of(make_segmenter(params), _warm_cloud(), 1.8, params, obstacles=obstacles)
    segmenters: dict[str, Any] = {}
    exchange: Exchange | None = None
    conn.send(("ready", os.getpid()))
    while True:
        try:
            message = conn.recv()
            if message is None:
                return
            if message[0] == "exchange":
                fd = reduction.recv_handle(conn)
                if exchange is not None:
                    exchange.close()
                exchange = Exchange(fd, message[1])
                continue
        except (EOFError, OSError):
            return
        _, name, height_m, n = message
        try:
            if exchange is None or not exchange.fits(n):
                raise ValueError(f"a cloud of {n} points and no exchange it fits in")
            segmenter = segmenters.get(name)
            if segmenter is None:
                segmenter = segmenters[name] = make_segmenter(params)
            split = split_of(segmenter, exchange.points(n), height_m, params, obstacles=obstacles)
            exchange.mask(n, 0)[:] = split.ground
            if split.obstacle is not None:
                exchange.mask(n, 1)[:] = split.obstacle
            answer: tuple = ("split", split.refined_off, split.obstacle is not None)
        except Exception as exc:  # the service counts it; the worker goes on
            answer = ("error", f"{type(exc).__name__}: {exc}")
        try:
            conn.send(answer)
        except (EOFError, OSError):
            return


class WorkersFailed(RuntimeError):
    """The segmentation workers could not be started (one ended as it started, or was not ready in time)."""


class Pending:
    """One raw cloud handed to a worker: :attr:`done` once answered (:attr:`split`) or lost (:attr:`error`)."""

    __slots__ = ("name", "levelled", "split", "error", "sent_s")

    def __init__(self, name: str, levelled: Levelled) -> None:
        self.name = name
        self.levelled = levelled
        self.split: Split | None = None
        self.error: Exception | None = None
        self.sent_s: float | None = None  # time.monotonic() when it went down the pipe

    @property
    def done(self) -> bool:
        return self.split is not None or self.error is not None


class _Worker:
    """One worker process, its end of the pipe and the clouds given to it, oldest first."""

    def __init__(self, index: int, ctx: Any, params: SegmentationParams, obstacles: bool) -> None:
        self.index = index
        self.conn, child = ctx.Pipe(duplex=True)
        self.process = ctx.Process(target=_serve, args=(child, params, obstacles, os.getpid()),
                                   name=f"slopemap-segmentation-{index}", daemon=True)
        self.process.start()
        child.close()  # the worker's end lives in the worker alone: its death is this end's EOF
        self.ready = False
        self.queue: collections.deque[Pending] = collections.deque()
        self.exchange: Exchange | None = None  # made on its first cloud

    @property
    def in_flight(self) -> Pending | None:
        head = self.queue[0] if self.queue else None
        return head if head is not None and head.sent_s is not None else None


class SegmentationWorkers:
    """``count`` worker processes segmenting raw clouds, each source always in the same one.

    Not thread-safe: one thread (the service's worker) submits and polls.

    Args:
        params: ``input.ground_segmentation``.
        count: how many processes (>= 1).
        obstacles: keep the obstacle points (``core.obstacles.enabled``).
        counters: where ``segmentation_worker_restarts`` is counted.
        logger: where starts, deaths and restarts are told.
    """

    def __init__(self, params: SegmentationParams, count: int, *, obstacles: bool, counters: Counters,
                 logger: logging.Logger) -> None:
        if count < 1:
            raise ValueError(f"compute.segmentation_workers must be >= 1 for worker processes, got {count}")
        self._params = params
        self._obstacles = obstacles
        self._counters = counters
        self._log = logger
        # spawn, not fork: the service's process has Zenoh's and numba's threads, which fork would not carry
        self._ctx = multiprocessing.get_context("spawn")
        self._count = count
        self._workers: list[_Worker] = []
        self._assigned: dict[str, int] = {}  # source -> its worker, for good

    @property
    def ready(self) -> bool:
        """Whether every worker is ready (a restarted one becomes ready at a :meth:`poll`)."""
        return bool(self._workers) and all(w.ready for w in self._workers)

    @property
    def pids(self) -> list[int | None]:
        """The workers' process ids, by worker."""
        return [w.process.pid for w in self._workers]

    def start(self, timeout_s: float = READY_TIMEOUT_S) -> None:
        """:meth:`launch` then :meth:`wait_ready`."""
        self.launch()
        self.wait_ready(timeout_s)

    def launch(self) -> None:
        """Start every worker process; they get ready on their own (:meth:`wait_ready`)."""
        self._workers = [_Worker(i, self._ctx, self._params, self._obstacles) for i in range(self._count)]

    def wait_ready(self, timeout_s: float = READY_TIMEOUT_S) -> None:
        """Wait until every launched worker is ready.

        Raises:
            WorkersFailed: a worker ended or was not ready within ``timeout_s`` (every worker is stopped).
        """
        deadline = time.monotonic() + timeout_s
        for worker in self._workers:
            while not worker.ready:
                left = deadline - time.monotonic()
                why = None
                if left <= 0:
                    why = f"was not ready in {timeout_s:g} s"
                elif worker.conn.poll(min(left, 0.5)):
                    try:
                        worker.ready = worker.conn.recv()[0] == "ready"
                    except (EOFError, OSError):
                        why = "ended as it started"
                elif not worker.process.is_alive():
                    why = "ended as it started"
                if why is not None:  # at start a worker that fails is a fault to tell, not to retry
                    code = worker.process.exitcode
                    self.close()
                    raise WorkersFailed(f"segmentation worker {worker.index} {why} (exit code {code}); "
                                       "its output is in the service's log")
        self._log.info("%d segmentation worker processes ready: pids %s", self._count,
                       ", ".join(str(p) for p in self.pids))

    def worker_of(self, name: str) -> int:
        """The worker of source ``name``: assigned on its first cloud, in turn, and kept."""
        index = self._assigned.get(name)
        if index is None:
            index = self._assigned[name] = len(self._assigned) % self._count
        return index

    def submit(self, name: str, levelled: Levelled) -> Pending:
        """Hand source ``name``'s levelled cloud to its worker (queued behind the one it has, if any).

        Raises:
            Rejected: ``segmentation_worker_down``: its worker is being restarted.
        """
        worker = self._workers[self.worker_of(name)]
        if not worker.ready and worker.conn.poll():  # a restarted one may have become ready since
            self._read(worker)
            worker = self._workers[self.worker_of(name)]
        if not worker.ready:
            raise Rejected("segmentation_worker_down", f"the segmentation worker of {name} is restarting; "
                                                       "its clouds are refused until it is ready")
        pending = Pending(name, levelled)
        worker.queue.append(pending)
        self._send_next(worker)
        return pending

    def poll(self, timeout_s: float = 0.0, wake: int | None = None) -> None:
        """Read every answer there is, waiting up to ``timeout_s`` s for one (or for descriptor
        ``wake`` to be readable); replace workers that ended or hung (their clouds fail with
        ``segmentation_worker_down``)."""
        waiting = {w.conn: w for w in self._workers if w.queue or not w.ready}
        sentinels = [w.process.sentinel for w in self._workers]  # an idle worker's death is seen too
        for ready in wait([*waiting, *sentinels, *([] if wake is None else [wake])], timeout_s):
            worker = waiting.get(ready)  # type: ignore[call-overload]
            if worker is not None:
                self._read(worker)
        now = time.monotonic()
        for worker in list(self._workers):
            if worker.process.is_alive():
                head = worker.in_flight
                if head is not None and now - head.sent_s > ANSWER_TIMEOUT_S:  # type: ignore[operator]
                    self._replace(worker, f"gave no answer in {ANSWER_TIMEOUT_S:g} s")
                continue
            while self._current(worker) and worker.conn.poll():  # what it said before it ended counts
                self._read(worker)
            if self._current(worker):
                self._replace(worker, f"ended (exit code {worker.process.exitcode})")

    def close(self, timeout_s: float = 2.0) -> None:
        """Stop every worker: the pipe ends, then SIGTERM, then SIGKILL for one that lingers."""
        for worker in self._workers:
            try:
                worker.conn.send(None)
            except (OSError, ValueError):
                pass
            worker.conn.close()
            if worker.exchange is not None:
                worker.exchange.close()
        deadline = time.monotonic() + timeout_s
        for worker in self._workers:
            worker.process.join(max(0.0, deadline - time.monotonic()))
            if worker.process.is_alive():
                worker.process.terminate()
                worker.process.join(1.0)
            if worker.process.is_alive():
                worker.process.kill()
                worker.process.join(1.0)
        self._workers = []

    # ------------------------------------------------------------------ inside

    def _current(self, worker: _Worker) -> bool:
        """Whether ``worker`` is still in service (not replaced)."""
        return self._workers[worker.index] is worker

    def _send_next(self, worker: _Worker) -> None:
        if not worker.queue or worker.in_flight is not None:
            return  # one cloud at a time: a worker blocked on its answer must never meet us blocked on a send
        head = worker.queue[0]
        head.sent_s = time.monotonic()
        seen = head.levelled.seen_m
        n = len(seen)
        try:
            if worker.exchange is None or not worker.exchange.fits(n):
                exchange, fd = Exchange.create(n)
                try:
                    worker.conn.send(("exchange", exchange.size_bytes))
                    reduction.send_handle(worker.conn, fd, worker.process.pid)
                finally:
                    os.close(fd)
                if worker.exchange is not None:
                    worker.exchange.close()
                worker.exchange = exchange
            worker.exchange.points(n)[:] = seen  # the worker reads it only once told, and answers before the next
            worker.conn.send(("cloud", head.name, head.levelled.height_m, n))
        except (OSError, ValueError) as exc:
            self._replace(worker, f"took no cloud ({exc})")

    def _read(self, worker: _Worker) -> None:
        try:
            answer = worker.conn.recv()
        except (EOFError, OSError) as exc:
            self._replace(worker, f"ended ({type(exc).__name__}, exit code {worker.process.exitcode})")
            return
        if answer[0] == "ready":
            worker.ready = True
            self._send_next(worker)
            return
        head = worker.in_flight
        if head is None:  # nothing asked: a stray answer is a worker out of step
            self._replace(worker, "answered a cloud it was not given")
            return
        worker.queue.popleft()
        if answer[0] == "split" and worker.exchange is not None:
            n = len(head.levelled.seen_m)  # copied out: the exchange takes the next cloud
            obstacle = worker.exchange.mask(n, 1).copy() if answer[2] else None
            head.split = Split(worker.exchange.mask(n, 0).copy(), obstacle, int(answer[1]))
        else:
            head.error = RuntimeError(f"segmentation worker {worker.index} failed on a cloud of {head.name}: "
                                      f"{answer[1]}")
        self._send_next(worker)

    def _replace(self, worker: _Worker, why: str) -> None:
        """Fail ``worker``'s clouds, end it, and start another in its place (ready later, at a poll)."""
        self._log.error("segmentation worker %d (pid %s) %s: its clouds are refused until a new one is ready",
                        worker.index, worker.process.pid, why)
        lost = Rejected("segmentation_worker_down", f"segmentation worker {worker.index} {why}")
        for pending in worker.queue:
            pending.error = lost
        worker.queue.clear()
        worker.conn.close()
        if worker.exchange is not None:
            worker.exchange.close()
        if worker.process.is_alive():
            worker.process.kill()
        worker.process.join(1.0)
        with contextlib.suppress(ValueError):  # its sentinel's descriptor, unless it is somehow still alive
            worker.process.close()
        self._counters.add("segmentation_worker_restarts")
        self._workers[worker.index] = _Worker(worker.index, self._ctx, self._params, self._obstacles)
