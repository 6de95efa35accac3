""":class:`PoseTrack`: the buffered poses, shared by the pose callback and the cloud worker.

The pose callback adds (judging resets as it does); the worker looks poses up at cloud stamps,
waiting a little for a pose that has not arrived yet (:func:`~slopemap.pipeline.pose_wait.pose_wait_ns`).
One lock guards the buffer, the arrivals and a pending reset; a condition on it wakes a waiting
cloud when a pose arrives.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from typing import Any

from slopemap.config import ServiceConfig
from slopemap.core.pose import PERIOD_GAPS, Pose, PoseBuffer
from slopemap.pipeline.pose_wait import POSES_FLOWING_NS, pose_wait_ns
from slopemap.pipeline.resets import ResetRule


class PoseTrack:
    """Time-ordered poses, their arrivals and the reset they asked for. Thread-safe.

    Args:
        buffer: the pose buffer (owned from here on; the track locks it).
        resets: judges each added pose against the newest buffered one.
        wait_margin_ns: ``input.pose_wait_ms`` in ns (0: a lookup never waits).
        wall_ns: wall clock, ns (arrival times; whether poses are still arriving).
    """

    def __init__(self, buffer: PoseBuffer, resets: ResetRule, *, wait_margin_ns: int,
                 wall_ns: Callable[[], int]) -> None:
        self._buffer = buffer
        self._resets = resets
        self._wait_margin_ns = wait_margin_ns
        self._wall_ns = wall_ns
        self._lock = threading.Lock()
        self._arrived = threading.Condition(self._lock)
        #: wall-clock arrivals of the newest poses, ns: the wait must cover the gap between arrivals
        self._arrivals_ns: deque[int] = deque(maxlen=PERIOD_GAPS + 1)
        self._reset_pending: str | None = None  # reason, set by add, taken by the worker
        self._restarted_ns: int | None = None  # wall clock of the last clear: a new stream starts
        self._first_cloud_ns: int | None = None  # wall clock of the first lookup that could wait

    @classmethod
    def of(cls, cfg: ServiceConfig, wall_ns: Callable[[], int]) -> PoseTrack:
        """The track ``cfg.input`` and ``cfg.reset`` describe."""
        inp = cfg.input
        max_gap_ns = None if inp.pose_max_gap_ms is None else int(round(inp.pose_max_gap_ms * 1e6))
        buffer = PoseBuffer(inp.pose_buffer_len, int(round(inp.pose_tolerance_ms * 1e6)), max_gap_ns)
        return cls(buffer, ResetRule.of(cfg.reset), wait_margin_ns=int(round(inp.pose_wait_ms * 1e6)),
                   wall_ns=wall_ns)

    # ------------------------------------------------------------ the pose callback

    def add(self, pose: Pose) -> tuple[str, str] | None:
        """Buffer ``pose`` and wake a waiting cloud; ``(reason, detail)`` when it resets the map.

        A reset empties the buffer first (what it holds belongs to the time before) and stays
        pending until :meth:`take_reset`.
        """
        with self._lock:
            reset = self._resets.after_pose(self._buffer.latest, pose)
            if reset is not None:
                self._buffer.clear()
                self._reset_pending = reset[0]
            self._buffer.add(pose)
            self._arrivals_ns.append(self._wall_ns())
            self._arrived.notify_all()
        return reset

    # ------------------------------------------------------------ the worker

    def take_reset(self) -> str | None:
        """The reason of the reset a pose asked for since the last call, None if none."""
        with self._lock:
            reason, self._reset_pending = self._reset_pending, None
        return reason

    def clear(self) -> None:
        """Forget every buffered pose (time went back: they belong to the time before). Until the
        next pose arrives, the stream counts as arriving since now: a cloud that went back with it
        waits for the restarted stream's first pose, which it may have overtaken."""
        with self._lock:
            self._buffer.clear()
            self._restarted_ns = self._wall_ns()

    def wait_ns(self, stamp_ns: int) -> int:
        """How long a cloud stamped ``stamp_ns`` would wait now for a later pose, ns (0: not at all);
        :func:`~slopemap.pipeline.pose_wait.pose_wait_ns` of the buffer now."""
        with self._lock:
            return self._wait_ns(stamp_ns)

    def _wait_ns(self, stamp_ns: int) -> int:
        arrivals: Any = self._arrivals_ns
        if not arrivals and self._restarted_ns is None:
            # Before the first pose no period is known: the first clouds may have overtaken the
            # first pose by a moment, so they wait the margin alone, and only in the first second.
            first = self._first_cloud_ns
            recent = first is not None and self._wall_ns() - first < POSES_FLOWING_NS
            return self._wait_margin_ns if recent else 0
        restarted = self._restarted_ns
        if restarted is not None and (not arrivals or arrivals[-1] < restarted):
            arrivals = [restarted]
        return pose_wait_ns(stamp_ns, self._buffer, arrivals, self._wall_ns(), self._wait_margin_ns)

    def lookup(self, stamp_ns: int, *, wait: bool = False) -> tuple[Pose | None, bool | None]:
        """The pose at ``stamp_ns`` (:meth:`PoseBuffer.lookup`, None: none is close enough), and
        how a wait for a later pose ended: True when one arrived, False when the wait ran out,
        None when it did not wait.

        With ``wait``, a cloud newer than every pose first waits :meth:`wait_ns` (wall clock) for
        a pose at or after its stamp, then takes what the buffer gives. Before the first pose ever,
        the clouds of the first second wait ``input.pose_wait_ms`` alone for the first pose they
        may have overtaken; later ones do not wait.
        """
        with self._lock:
            if wait and self._first_cloud_ns is None:
                self._first_cloud_ns = self._wall_ns()
            wait_ns = self._wait_ns(stamp_ns) if wait else 0
            if wait_ns <= 0:
                return self._buffer.lookup(stamp_ns), None
            fallback = self._buffer.lookup(stamp_ns)
            arrived = self._arrived.wait_for(lambda: self._has_pose_at_or_after(stamp_ns), wait_ns / 1e9)
            found = self._buffer.lookup(stamp_ns)
            # A pose or time jump may have cleared the buffer meanwhile: keep what the cloud
            # arrived with rather than refusing it.
            return (found if found is not None else fallback), arrived

    def has_pose_at_or_after(self, stamp_ns: int) -> bool:
        """True once a buffered pose is at or after ``stamp_ns``: what a waiting cloud waits for."""
        with self._lock:
            return self._has_pose_at_or_after(stamp_ns)

    def _has_pose_at_or_after(self, stamp_ns: int) -> bool:
        latest = self._buffer.latest
        return latest is not None and latest.stamp_ns >= stamp_ns

    # ------------------------------------------------------------ readings

    @property
    def last_arrival_ns(self) -> int | None:
        """Wall-clock arrival of the newest pose added, ns; None before the first."""
        with self._lock:
            return self._arrivals_ns[-1] if self._arrivals_ns else None

    @property
    def max_gap_ns(self) -> int:
        """The widest gap between two poses a lookup interpolates across now, ns."""
        with self._lock:
            return self._buffer.max_gap_ns

    @property
    def tolerance_ns(self) -> int:
        """How far from the nearest pose a stamp no two poses bracket may be, ns."""
        return self._buffer.tolerance_ns
