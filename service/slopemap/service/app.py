"""`slopemap serve`: the Zenoh microservice around the core.

Threads:
- Zenoh callbacks: the cloud callback copies the payload into a latest-only slot (counting
  overwritten samples as drops for overload); the pose callback decodes the pose into the
  time-ordered buffer; the query callback enqueues the query. None of them blocks or calls Zenoh.
- worker: takes the newest cloud, runs the pipeline, publishes tiles (congestion control BLOCK),
  the CDR OccupancyGrid and GridMap. When the map goes stale (no cloud made it for
  ``publish.stale_after_s``) it publishes it once more with cost and lethal unknown.
- queries: answers ``{ns}/slope_map/latest`` from the latest snapshot (one update, all layers),
  stale-masked the same way; the reply's attachment is msgpack ``{age_s, stale}``.
- status: publishes Status every ``publish.status_period_s``.
- main: declares everything, then the liveliness token (ready), waits for SIGTERM/SIGINT, closes.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import os
import queue
import signal
import sys
import threading
import time
from typing import Any

import cv2
import msgpack
import numpy as np
import psutil
import zenoh

from slopemap import __version__, wire
from slopemap.config import ConfigError, ServiceConfig
from slopemap.core import layers as L
from slopemap.core.snapshot import MapSnapshot
from slopemap.service.logutil import setup_logging
from slopemap.service.session import build_zenoh_config
from slopemap.service.status import Counters, UpdateTimes
from slopemap.service.worker import LatestSlot, Pipeline, RawSample

MSGPACK = zenoh.Encoding("application/msgpack")
CDR = zenoh.Encoding("application/cdr")


#: Layers that a stale map publishes and returns as unknown: what a planner acts on.
STALE_UNKNOWN_LAYERS = (L.COST, L.LETHAL)


def stale_view(snapshot: MapSnapshot) -> MapSnapshot:
    """``snapshot`` with :data:`STALE_UNKNOWN_LAYERS` all unknown (cost -1, lethal 255).

    A map nobody has updated for a while must not keep telling a planner that cells are free;
    the slope layers stay, for display and diagnosis.
    """
    layers = dict(snapshot.layers)
    for name in STALE_UNKNOWN_LAYERS:
        if name in layers:
            unknown = np.full(layers[name].shape, L.unknown_value(name), dtype=layers[name].dtype)
            unknown.flags.writeable = False
            layers[name] = unknown
    return dataclasses.replace(snapshot, layers=layers)


class MapPublisher:
    """Publishes one snapshot: tiles of every configured layer, then the CDR costmap and GridMap."""

    def __init__(self, session: zenoh.Session, cfg: ServiceConfig, counters: Counters, logger: logging.Logger) -> None:
        self.session = session
        self.cfg = cfg
        self.counters = counters
        self.log = logger
        keys = cfg.keys.resolved()
        self.tile_prefix = keys["tile_prefix"]
        pub = cfg.publish
        opts = {"congestion_control": zenoh.CongestionControl.BLOCK, "express": pub.express}
        self.costmap = session.declare_publisher(keys["costmap"], encoding=CDR, **opts) if pub.costmap else None
        self.grid_map = session.declare_publisher(keys["grid_map"], encoding=CDR, **opts) if pub.grid_map else None
        self._opts = opts
        self._last_publish: float | None = None

    def due(self) -> bool:
        """True when the rate limit (``min_period_s``) would let a publication through now."""
        return self._last_publish is None or time.monotonic() - self._last_publish >= self.cfg.publish.min_period_s

    def publish(self, snapshot: MapSnapshot) -> bool:
        """Publish unless the last publication was less than ``min_period_s`` ago; True if published."""
        pub = self.cfg.publish
        now = time.monotonic()
        if self._last_publish is not None and now - self._last_publish < pub.min_period_s:
            self.counters.add("publications_skipped_rate_limit")
            return False
        self._last_publish = now
        frame = self.cfg.input.map_frame
        try:
            if pub.tile_layers:
                for suffix, payload in wire.encode_tiles(snapshot, pub.tile_layers, self.cfg.core.grid.tile_size, frame):
                    self.session.put(f"{self.tile_prefix}/{suffix}", payload, encoding=MSGPACK, **self._opts)
            if self.costmap is not None:
                self.costmap.put(wire.encode_occupancy_grid_cdr(snapshot, frame))
            if self.grid_map is not None:
                self.grid_map.put(wire.encode_grid_map_cdr(snapshot, pub.grid_map_layers, frame))
        except zenoh.ZError as exc:
            self.counters.add("publish_errors")
            self.log.warning("publication of map seq %d failed: %s", snapshot.seq, exc)
            return False
        self.counters.add("publications")
        return True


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
    unknown = [n for n in names if n not in L.ALL]
    if unknown:
        raise ValueError(f"unknown layer {unknown[0]!r}; layers are {', '.join(L.ALL)}")
    return list(dict.fromkeys(names)), fmt


class Service:
    """One running service: a session, its declarations and three threads."""

    def __init__(self, cfg: ServiceConfig, logger: logging.Logger) -> None:
        self.cfg = cfg
        self.log = logger
        self.keys = cfg.keys.resolved()
        self.counters = Counters()
        self.times = UpdateTimes()
        self.pipeline = Pipeline(cfg, self.counters, self.times, logger)
        self.clouds = LatestSlot()
        self.queries: queue.Queue[zenoh.Query] = queue.Queue(maxsize=32)
        self.stop = threading.Event()
        self.started_ns = time.monotonic_ns()
        self.session: zenoh.Session | None = None
        self._threads: list[threading.Thread] = []
        self._declared: list[Any] = []
        self._token: Any = None
        self._proc = psutil.Process(os.getpid())
        self._stale_published: MapSnapshot | None = None  # the snapshot last published as stale
        self._stale_cache: tuple[MapSnapshot, MapSnapshot] | None = None  # (snapshot, its stale view)

    # ------------------------------------------------------------------ callbacks (Zenoh threads)

    def _on_cloud(self, sample: zenoh.Sample) -> None:
        t = time.perf_counter_ns()
        payload, encoding = sample.payload.to_bytes(), str(sample.encoding)
        if not self.pipeline.screen_cloud(payload, encoding):
            self.clouds.refuse()
            return
        self.clouds.put(RawSample(payload, encoding, t))

    def _on_pose(self, sample: zenoh.Sample) -> None:
        self.pipeline.on_pose(sample.payload.to_bytes(), str(sample.encoding))

    def _on_query(self, query: zenoh.Query) -> None:
        try:
            self.queries.put_nowait(query)
        except queue.Full:
            self.counters.add("queries_rejected")
            self.counters.add("queries_rejected_busy")
            # dropping the query without a reply lets the querier time out; no Zenoh call here

    # ------------------------------------------------------------------ threads

    def _worker(self, publisher: MapPublisher) -> None:
        while not self.stop.is_set():
            raw = self.clouds.take(timeout=0.25)
            snapshot = None
            if raw is not None:
                snapshot = self.pipeline.process_cloud(raw.payload, raw.encoding, received_ns=raw.received_ns)
            if self.stop.is_set():
                break
            if snapshot is not None:
                publisher.publish(snapshot)
            else:  # idle, or the cloud was refused: the map may have gone stale
                self._publish_if_stale(publisher)

    def current_map(self) -> tuple[MapSnapshot, float, bool] | None:
        """``(snapshot, age_s, stale)`` of the map to serve (stale-masked when stale), None before one.

        ``age_s`` is the time since the cloud of the snapshot arrived (monotonic clock, so message
        stamps and wall-clock jumps do not change it).
        """
        timed = self.pipeline.latest_timed  # one object = one update
        if timed is None:
            return None
        snapshot, received_ns = timed
        age_s = max(0.0, (time.perf_counter_ns() - received_ns) / 1e9)
        limit = self.cfg.publish.stale_after_s
        if limit <= 0 or age_s <= limit:
            return snapshot, age_s, False
        cache = self._stale_cache
        if cache is None or cache[0] is not snapshot:
            cache = self._stale_cache = (snapshot, stale_view(snapshot))
        return cache[1], age_s, True

    def _publish_if_stale(self, publisher: MapPublisher) -> None:
        current = self.current_map()
        if current is None or not current[2]:
            return
        snapshot = self.pipeline.latest
        if snapshot is None or snapshot is self._stale_published or not publisher.due():
            return  # already told, or the rate limit says later (checked again on the next idle turn)
        self._stale_published = snapshot
        self.counters.add("map_stale_events")
        self.log.warning("map seq %d is stale: its cloud arrived %.1f s ago (publish.stale_after_s = %g); "
                         "publishing cost and lethal as unknown", snapshot.seq, current[1],
                         self.cfg.publish.stale_after_s)
        publisher.publish(current[0])

    def _answer_queries(self) -> None:
        while not self.stop.is_set():
            try:
                query = self.queries.get(timeout=0.25)
            except queue.Empty:
                continue
            self.counters.add("queries")
            try:
                self._answer(query)
            except zenoh.ZError as exc:
                self.log.warning("reply to a query failed: %s", exc)
            finally:
                query.drop()

    def _answer(self, query: zenoh.Query) -> None:
        try:
            layers, fmt = parse_query(query.parameters)
        except ValueError as exc:
            self.counters.add("queries_rejected")
            self.counters.add("queries_rejected_bad_parameters")
            query.reply_err(str(exc))
            return
        current = self.current_map()
        if current is None:
            self.counters.add("queries_rejected")
            self.counters.add("queries_rejected_no_map")
            query.reply_err("no map yet: no cloud has been processed")
            return
        snapshot, age_s, stale = current
        if layers is None:
            layers = [n for n in L.ALL if n in snapshot.layers] + [n for n in snapshot.layers if n not in L.ALL]
        missing = [n for n in layers if n not in snapshot.layers]
        if missing:
            self.counters.add("queries_rejected")
            self.counters.add("queries_rejected_bad_parameters")
            query.reply_err(f"layer {missing[0]!r} is not in the map")
            return
        frame = self.cfg.input.map_frame
        attachment = msgpack.packb({"age_s": round(age_s, 6), "stale": stale})
        if stale:
            self.counters.add("queries_stale")
        if fmt == "cdr":
            query.reply(self.keys["latest"], wire.encode_grid_map_cdr(snapshot, layers, frame), encoding=CDR,
                        attachment=attachment)
        else:
            query.reply(self.keys["latest"], wire.encode_gridmap(snapshot, layers, frame, age_s=age_s, stale=stale),
                        encoding=MSGPACK, attachment=attachment)

    def _status_loop(self, publisher: zenoh.Publisher) -> None:
        period = self.cfg.publish.status_period_s
        while not self.stop.wait(period):
            try:
                publisher.put(self.status_payload())
            except zenoh.ZError as exc:
                self.log.debug("status publication failed: %s", exc)
            except Exception:
                self.log.exception("status encoding failed")

    def status_payload(self) -> bytes:
        counters = self.counters.snapshot()
        counters["clouds_received"] = self.clouds.received
        counters["clouds_dropped_overload"] = self.clouds.dropped
        snap = self.pipeline.latest
        cloud_age, pose_age = self.pipeline.ages_s()
        current = self.current_map()
        map_age, map_stale = (None, None) if current is None else current[1:]
        return wire.encode_status(
            stamp_ns=time.time_ns(),
            frame_id=self.cfg.input.map_frame,
            version=__version__,
            uptime_s=(time.monotonic_ns() - self.started_ns) / 1e9,
            counters=counters,
            update_ms=self.times.summary(),
            map_origin=None if snap is None else snap.origin_m,
            map_shape=None if snap is None else snap.shape,
            map_seq=None if snap is None else snap.seq,
            last_error=self.pipeline.last_error,
            cloud_age_s=cloud_age,
            pose_age_s=pose_age,
            rss_bytes=self._proc.memory_info().rss,
            map_age_s=map_age,
            map_stale=map_stale,
        )

    # ------------------------------------------------------------------ lifecycle

    def start(self) -> None:
        if self.cfg.compute.threads:
            cv2.setNumThreads(self.cfg.compute.threads)
        wire.warm_up_cdr()  # before ready: otherwise the first map pays ~30 ms of serialiser generation
        conf = build_zenoh_config(self.cfg.zenoh)
        self.session = session = zenoh.open(conf)
        keys = self.keys
        self._declared.append(session.declare_subscriber(keys["cloud"], self._on_cloud))
        self._declared.append(session.declare_subscriber(keys["pose"], self._on_pose))
        self._declared.append(session.declare_queryable(keys["latest"], self._on_query))
        status_pub = session.declare_publisher(keys["status"], encoding=MSGPACK)
        self._declared.append(status_pub)
        publisher = MapPublisher(session, self.cfg, self.counters, self.log)
        for name, target, args in (("worker", self._worker, (publisher,)),
                                   ("queries", self._answer_queries, ()),
                                   ("status", self._status_loop, (status_pub,))):
            thread = threading.Thread(target=target, args=args, name=f"slopemap-{name}", daemon=True)
            thread.start()
            self._threads.append(thread)
        self._token = session.liveliness().declare_token(keys["alive"])
        self.log.info("ready in %.0f ms: zid %s, clouds on %s, poses on %s, map on %s/**, token %s, "
                      "%d OpenCV threads", (time.monotonic_ns() - self.started_ns) / 1e6, session.zid(),
                      keys["cloud"], keys["pose"], keys["tile_prefix"], keys["alive"], cv2.getNumThreads())

    def close(self) -> None:
        self.stop.set()
        self.clouds.wake()
        if self._token is not None:
            try:
                self._token.undeclare()
            except zenoh.ZError:
                pass
        for thread in self._threads:
            thread.join(timeout=1.0)
            if thread.is_alive():
                self.log.warning("thread %s did not stop within 1 s", thread.name)
        if self.session is not None:
            self.session.close()
        self.log.info("stopped: %s", " ".join(f"{k}={v}" for k, v in sorted(self.counters.snapshot().items()) if v))


def configure(parser: argparse.ArgumentParser) -> None:
    from slopemap.configcli import add_config_flags

    add_config_flags(parser)


def run(args: argparse.Namespace) -> int:
    from slopemap.configcli import load_from_args

    try:
        cfg = load_from_args(args).config
    except ConfigError as exc:
        print(f"slopemap serve: {exc}", file=sys.stderr)
        return 2
    logger = setup_logging(cfg.log.level)
    service = Service(cfg, logger)
    stop = service.stop

    received: list[int] = []

    def on_signal(signum: int, _frame: object) -> None:  # only sets the event: no locks in a handler
        received.append(signum)
        stop.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        try:
            service.start()
        except ValueError as exc:  # a zenoh override zenoh refused
            print(f"slopemap serve: {exc}", file=sys.stderr)
            return 2
        except zenoh.ZError as exc:
            logger.error("cannot open the Zenoh session: %s", exc)
            return 1
        while not stop.wait(0.5):
            pass
        if received:
            logger.info("%s received, stopping", signal.Signals(received[0]).name)
    finally:
        service.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0
