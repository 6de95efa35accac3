"""Answering ``{ns}/slope_map/latest``: the parameters, the reply and its refusals.

The query callback only enqueues (a full queue drops the query, counted, and the querier times
out); one thread replies from the latest snapshot, stale-masked like the publications, with the
msgpack attachment ``{age_s, stale, lethal_slope_deg}`` (and ``heading_bins`` with the traverse layers).
"""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Callable
from typing import Any

import msgpack
import zenoh

from slopemap import wire
from slopemap.config import ServiceConfig
from slopemap.core.layers import ALL
from slopemap.core.snapshot import MapSnapshot
from slopemap.pipeline import Counters
from slopemap.service.encodings import CDR_ENCODING, MSGPACK_ENCODING

#: ``(snapshot, age_s, stale)`` of the map to serve, or None before the first.
CurrentMap = Callable[[], "tuple[MapSnapshot, float, bool] | None"]


def parse_query(parameters: Any) -> tuple[list[str] | None, str]:
    """``(layers, format)`` of a ``latest`` query (layers None: all); ValueError with the reason."""
    raw_layers = parameters.get("layers") if parameters is not None else None
    raw_format = parameters.get("format") if parameters is not None else None
    fmt = (raw_format or "msgpack").strip().lower()
    if fmt not in ("msgpack", "cdr"):
        raise ValueError(f"unknown format {raw_format!r}; use format=msgpack or format=cdr")
    if raw_layers is None or not raw_layers.strip():
        return None, fmt
    names = [n.strip() for n in raw_layers.split(",") if n.strip()]
    unknown = [n for n in names if n not in ALL]
    if unknown:
        raise ValueError(f"unknown layer {unknown[0]!r}; layers are {', '.join(ALL)}")
    return list(dict.fromkeys(names)), fmt


class LatestQueries:
    """The queue and the replies of the ``latest`` queryable.

    Args:
        cfg: the service configuration (keys, map frame).
        counters: where ``queries*`` counts go.
        current_map: the map to serve now (see :data:`CurrentMap`).
        logger: the service logger.
        max_queued: queries waiting at most; more are dropped and counted busy.
    """

    def __init__(self, cfg: ServiceConfig, counters: Counters, current_map: CurrentMap, logger: logging.Logger,
                 *, max_queued: int = 32) -> None:
        self.cfg = cfg
        self.counters = counters
        self.log = logger
        self.key = cfg.keys.resolved()["latest"]
        self._current_map = current_map
        self.queries: queue.Queue[zenoh.Query] = queue.Queue(maxsize=max_queued)

    def on_query(self, query: zenoh.Query) -> None:
        """Zenoh callback: enqueue, never block, never call Zenoh."""
        try:
            self.queries.put_nowait(query)
        except queue.Full:
            self._count_rejected("busy")
            # dropping the query without a reply lets the querier time out; no Zenoh call here

    def run(self, stop: threading.Event) -> None:
        """The query thread: answer queued queries until ``stop`` is set."""
        while not stop.is_set():
            try:
                query = self.queries.get(timeout=0.25)
            except queue.Empty:
                continue
            self.counters.add("queries")
            try:
                self.answer(query)
            except zenoh.ZError as exc:
                self.log.warning("reply to a query failed: %s", exc)
            finally:
                query.drop()

    def _count_rejected(self, reason: str) -> None:
        self.counters.add("queries_rejected")
        self.counters.add(f"queries_rejected_{reason}")

    def _refuse(self, query: zenoh.Query, reason: str, text: str) -> None:
        self._count_rejected(reason)
        query.reply_err(text)

    def answer(self, query: zenoh.Query) -> None:
        """Reply to one query with the map, or an error that says why not."""
        try:
            layers, fmt = parse_query(query.parameters)
        except ValueError as exc:
            self._refuse(query, "bad_parameters", str(exc))
            return
        current = self._current_map()
        if current is None:
            self._refuse(query, "no_map", "no map yet: no cloud has been processed")
            return
        snapshot, age_s, stale = current
        if layers is None:
            layers = [n for n in ALL if n in snapshot.layers] + [n for n in snapshot.layers if n not in ALL]
        missing = [n for n in layers if n not in snapshot.layers]
        if missing:
            self._refuse(query, "bad_parameters", f"layer {missing[0]!r} is not in the map")
            return
        frame = self.cfg.input.map_frame
        # the service's own threshold, so that a remote tool colours the map as the service decided it
        meta: dict[str, object] = {"age_s": round(age_s, 6), "stale": stale,
                                   "lethal_slope_deg": self.cfg.core.lethal.lethal_slope_deg}
        if self.cfg.core.traverse.enabled:
            meta["heading_bins"] = self.cfg.core.traverse.heading_bins  # how to read headings_blocked
        attachment = msgpack.packb(meta)
        if stale:
            self.counters.add("queries_stale")
        if fmt == "cdr":
            query.reply(self.key, wire.encode_grid_map_cdr(snapshot, layers, frame), encoding=CDR_ENCODING,
                        attachment=attachment)
        else:
            query.reply(self.key, wire.encode_grid_map_msgpack(snapshot, layers, frame, age_s=age_s, stale=stale),
                        encoding=MSGPACK_ENCODING, attachment=attachment)
