""":class:`InOrderClouds`: clouds begun one after another, raw ones segmented in worker processes,
ended in the order they began, so the map is the one :meth:`Pipeline.process_cloud` would make.

While a raw cloud of one source is segmented in its worker, the worker thread begins the next
cloud (decode, pose, deskew, levelling) and ends the ones whose segmentation came back; a cloud
of any kind waits for every cloud begun before it to end first. A source has at most one cloud
here at a time (:meth:`busy`), so a source that outruns its worker still loses its older clouds
in its latest-only slot, counted as dropped, and none pile up unseen.
"""

from __future__ import annotations

import collections

from slopemap.core.snapshot import MapSnapshot
from slopemap.pipeline.errors import Rejected
from slopemap.pipeline.pipeline import Begun, Pipeline
from slopemap.pipeline.segworkers import Pending, SegmentationWorkers
from slopemap.pipeline.sources import CloudInput
from slopemap.wire.errors import WireError


class InOrderClouds:
    """The worker thread's clouds with the segmentation in ``workers``. One thread calls it.

    Args:
        pipeline: the pipeline every cloud begins and ends in.
        workers: the started segmentation workers.
    """

    def __init__(self, pipeline: Pipeline, workers: SegmentationWorkers) -> None:
        self.pipeline = pipeline
        self.workers = workers
        self._queue: collections.deque[tuple[Begun, Pending | None]] = collections.deque()

    @property
    def pending(self) -> int:
        """Clouds begun and not yet ended."""
        return len(self._queue)

    def busy(self) -> frozenset[str]:
        """The sources with a cloud begun and not yet ended: their next cloud waits in its slot."""
        return frozenset(b.source.name for b, _ in self._queue if b.source is not None)

    def submit(self, payload: bytes, encoding: str | None, *, received_ns: int,
               source: CloudInput | None) -> list[MapSnapshot | None]:
        """Begin one cloud (a raw one handed to its worker); what ended meanwhile, in order: each a
        snapshot, or None for a refused cloud (counted). Never raises."""
        out: list[MapSnapshot | None] = []
        begun = self.pipeline.begin_cloud(payload, encoding, received_ns=received_ns, source=source,
                                          before_reset=lambda: out.extend(self.drain()))
        if begun is None:
            out.append(None)
        else:
            pending = None
            if begun.levelled is not None and begun.source is not None:
                try:
                    pending = self.workers.submit(begun.source.name, begun.levelled)
                except Exception as exc:  # Rejected: its worker is restarting; anything else, a bug here
                    if isinstance(exc, Rejected):
                        self.pipeline.refusals.cloud(exc, source)
                    else:
                        self.pipeline.refusals.internal(exc, source)
                    out.append(None)
                    return out + self.collect(0.0)
            self._queue.append((begun, pending))
        out.extend(self.collect(0.0))
        return out

    def collect(self, timeout_s: float = 0.0, wake: int | None = None) -> list[MapSnapshot | None]:
        """End the clouds at the head whose segmentation is back, waiting up to ``timeout_s`` s for
        the first of them, or, with nothing out, for a worker to die or be ready; the wait ends
        early when descriptor ``wake`` is readable (a new cloud). As :meth:`submit` says. Never raises."""
        out: list[MapSnapshot | None] = []
        head = self._queue[0][1] if self._queue else None
        ended_at_head = self._queue and (head is None or head.done)
        try:  # with nothing out, still: a worker's death or a restarted one's ready is read here
            self.workers.poll(0.0 if ended_at_head else timeout_s, wake)
        except Exception as exc:  # a bug in the hand-over must not end the service, nor hang the drain
            if head is not None and not head.done:
                head.error = exc
            else:
                self.pipeline.refusals.internal(exc, None if not self._queue else self._queue[0][0].source)
        while self._queue and (self._queue[0][1] is None or self._queue[0][1].done):
            begun, pending = self._queue.popleft()
            out.append(self._end(begun, pending))
        return out

    def drain(self, timeout_s: float = 0.25) -> list[MapSnapshot | None]:
        """End every cloud begun, waiting for the workers (each answers or is replaced in time)."""
        out: list[MapSnapshot | None] = []
        while self._queue:
            out.extend(self.collect(timeout_s))
        return out

    def _end(self, begun: Begun, pending: Pending | None) -> MapSnapshot | None:
        if pending is None:
            return self.pipeline.end_cloud(begun)
        if pending.error is not None:
            if isinstance(pending.error, WireError):
                self.pipeline.refusals.cloud(pending.error, begun.source)
            else:  # the segmentation failed in the worker: a bug, as it would be here
                try:
                    raise pending.error
                except Exception as exc:
                    self.pipeline.refusals.internal(exc, begun.source)
            return None
        return self.pipeline.end_cloud(begun, pending.split)
