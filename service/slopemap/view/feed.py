"""One namespace's map, kept current from Zenoh for the pages (the imperative shell of the view).

Zenoh callbacks only copy bytes into a latest-only table keyed by the sample's key (a tile, the
pose, the status) and wake one worker thread; the worker decodes, updates the
:class:`~slopemap.view.model.TileStore`, runs the ``latest`` queries (on start, when a page
connects, when the service comes back, and every ``view.refresh_s`` for the layers it does not
publish as tiles) and tells the web server what changed. Bad samples are refused with a reason,
counted and logged at most once per ``log.rate_limit_s`` per reason.
"""

from __future__ import annotations

import collections
import logging
import math
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh

from slopemap import wire
from slopemap.client import ClientError
from slopemap.client.query import latest_reply
from slopemap.config import ServiceConfig, ViewSection
from slopemap.core import layers as L
from slopemap.core.pose import quaternion_yaw
from slopemap.view.model import TileKey, TileStore, Track, Window, cut_tiles, status_json, window_from_origin

log = logging.getLogger("slopemap.view")
#: Most distinct keys waiting for the worker (a flood of made-up tile keys cannot grow memory).
MAX_PENDING = 1024
#: A pose newer than this places the window; older, the Status's window is used, s.
POSE_FRESH_S = 1.0
#: Layers seen as tiles this recently are not fetched by the refresh query, s.
TILED_FRESH_S = 3.0
#: Timeout of one ``latest`` query, s.
QUERY_TIMEOUT_S = 2.0
#: Least time between two whole ``latest`` queries, s.
FULL_QUERY_GAP_S = 1.0

Notify = Callable[[str, list[TileKey], bool], None]


class RateLimitedLog:
    """One warning per reason every ``period_s`` at most."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self._last: dict[str, float] = {}

    def warn(self, reason: str, text: str) -> None:
        now = time.monotonic()
        if now - self._last.get(reason, -math.inf) >= self.period_s:
            self._last[reason] = now
            log.warning("%s", text)


class Feed:
    """The map, vehicle, Status and liveliness of the service of namespace ``ns``.

    ``notify(ns, changed_tile_keys, state_changed)`` is called from the worker thread after each
    batch; it must only hand over (the web server's does ``call_soon_threadsafe``).
    """

    def __init__(self, session: zenoh.Session, cfg: ServiceConfig, view: ViewSection, ns: str, notify: Notify) -> None:
        self.ns = ns
        self.cfg = cfg
        self.view = view
        self.keys = cfg.keys.model_copy(update={"ns": ns}).resolved()
        self.store = TileStore(cfg.core.grid.tile_size)
        self.track = Track(view.track_s)
        self.window: Window | None = None
        self.vehicle: dict | None = None
        self.status: dict | None = None  # the status panel's fields (status_json)
        self.status_message: Any = None  # the latest wire Status itself (slopemap.wire.Status)
        self.alive: bool | None = None  # None: not seen yet
        self.rejected: collections.Counter[str] = collections.Counter()
        self.latest_queries = 0
        self._notify = notify
        self._session = session
        self._log = RateLimitedLog(cfg.log.rate_limit_s)
        self._cond = threading.Condition()
        self._pending: dict[str, tuple[str, bytes, str]] = {}
        self._want_full = True
        self._last_refresh = -math.inf
        self._refreshed_seq: int | None = None
        self._pose_at = -math.inf
        self._tiled_at: dict[str, float] = {}
        self._map_layers: set[str] = set()
        self._uptime_s = -1.0
        self._map_epoch: tuple[int, int] | None = None  # (resets counted, map seq) of the last Status
        self._stop = threading.Event()
        prefix = self.keys["tile_prefix"]
        self._subs = [
            session.declare_subscriber(f"{prefix}/**", self._callback("tile")),
            session.declare_subscriber(self.keys["pose"], self._callback("pose")),
            session.declare_subscriber(self.keys["status"], self._callback("status")),
            session.liveliness().declare_subscriber(self.keys["alive"], self._on_alive, history=True),
        ]
        self._thread = threading.Thread(target=self._run, name=f"view-feed-{ns}", daemon=True)
        self._thread.start()

    # --- Zenoh callbacks: copy and wake, nothing else -------------------------------------------
    def _callback(self, kind: str) -> Callable[[zenoh.Sample], None]:
        def on_sample(sample: zenoh.Sample) -> None:
            key = str(sample.key_expr)
            item = (kind, sample.payload.to_bytes(), str(sample.encoding))
            with self._cond:
                if key not in self._pending and len(self._pending) >= MAX_PENDING:
                    self.rejected["overflow"] += 1
                    return
                self._pending[key] = item
                self._cond.notify()
        return on_sample

    def _on_alive(self, sample: zenoh.Sample) -> None:
        with self._cond:
            self._pending["\0alive"] = ("alive", b"1" if sample.kind == zenoh.SampleKind.PUT else b"0", "")
            self._cond.notify()

    def request_full(self) -> None:
        """Ask for a whole ``latest`` soon (a page connected)."""
        with self._cond:
            self._want_full = True
            self._cond.notify()

    def close(self) -> None:
        self._stop.set()
        with self._cond:
            self._cond.notify()
        self._thread.join(timeout=QUERY_TIMEOUT_S + 3.0)
        for sub in self._subs:
            try:
                sub.undeclare()
            except zenoh.ZError:
                pass

    # --- the worker ------------------------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.is_set():
            with self._cond:
                if not self._pending:
                    self._cond.wait(0.2)
                batch, self._pending = self._pending, {}
            changed: list[TileKey] = []
            state = False
            for key, (kind, payload, encoding) in batch.items():
                try:
                    state |= self._handle(kind, key, payload, encoding, changed)
                except (wire.WireError, ValueError) as exc:
                    reason = f"{kind}_{getattr(exc, 'reason', 'bad')}"
                    self.rejected[reason] += 1
                    self._log.warn(reason, f"{self.ns}: refused a {kind} on {key}: {exc}")
            state |= self._maybe_query(changed)
            if self.window is not None:
                self.store.evict_outside(self.window)
            if changed or state:
                self._notify(self.ns, changed, state)

    def _handle(self, kind: str, key: str, payload: bytes, encoding: str, changed: list[TileKey]) -> bool:
        """Apply one sample; True when the page's state (not tiles) changed."""
        if kind == "tile":
            tile = wire.decode_tile_msgpack(payload)
            if tile.tile_size != self.store.tile_size:
                raise ValueError(f"tile_size {tile.tile_size} is not core.grid.tile_size {self.store.tile_size}")
            self._set_resolution(tile.resolution)
            self._tiled_at[tile.layer] = time.monotonic()
            k = (tile.layer, tile.tx, tile.ty)
            if self.store.put(k, tile.seq, tile.array.to_numpy()):
                changed.append(k)
            return False
        if kind == "pose":
            _, pose = wire.decode_pose(payload, encoding or None, ros_type=self.cfg.input.pose_type)
            x, y, _ = pose.position
            self.vehicle = {"x": x, "y": y, "z": pose.position[2], "yaw": quaternion_yaw(pose.orientation),
                            "q": list(pose.orientation), "stamp_ns": pose.stamp_ns}
            self._pose_at = now = time.monotonic()
            self.track.add(now, x, y)
            if self.window is not None:
                self.window = self.window.centred_on(x, y)
            return True
        if kind == "status":
            status = wire.decode_status_msgpack(payload)
            if status.uptime_s < self._uptime_s:  # restarted without us seeing its token go
                self._restarted()
            elif self._map_reset(status):  # the same service began a new map: its tiles' seq starts again
                self._restarted()
            self._uptime_s = status.uptime_s
            self.status = status_json(status, time.time())
            self.status_message = status
            stale_pose = time.monotonic() - self._pose_at > POSE_FRESH_S
            if status.map is not None and (self.window is None or stale_pose):
                r = self.store.resolution_m
                if r is not None:
                    self.window = window_from_origin((status.map.origin.x, status.map.origin.y), status.map.shape, r)
            return True
        if kind == "alive":
            up = payload == b"1"
            if up and self.alive is False:
                self._restarted()
            self.alive = up
            return True
        return False

    def _set_resolution(self, resolution_m: float) -> None:
        if self.store.resolution_m is not None and not math.isclose(self.store.resolution_m, resolution_m):
            self.store.clear()  # a service with another lattice: nothing held is valid
        self.store.resolution_m = resolution_m

    def _map_reset(self, status) -> bool:
        """True when ``status`` shows a new map since the last one: a reset counted, or the map's
        seq gone back (another service on the namespace)."""
        resets = sum(v for k, v in status.counters.items() if k.startswith("map_resets_"))
        seq = status.map.seq if status.map is not None else -1
        previous, self._map_epoch = self._map_epoch, (resets, seq)
        return previous is not None and (resets > previous[0] or seq < previous[1])

    def _restarted(self) -> None:
        """The service came back: a new map from seq 0, fetched whole."""
        self.store.clear()
        self.track.clear()
        self._uptime_s = -1.0
        self._map_epoch = None
        self._want_full = True
        self._refreshed_seq = None

    def _maybe_query(self, changed: list[TileKey]) -> bool:
        """Run a ``latest`` query when one is due; True when it brought a window."""
        now = time.monotonic()
        seq = self.status.get("seq") if self.status else None
        full = self._want_full
        refresh = self.view.refresh_s
        due = refresh > 0 and now - self._last_refresh >= refresh and seq is not None and seq != self._refreshed_seq
        if not (full or due) or self.alive is False:
            return False
        if full and now - self._last_refresh < FULL_QUERY_GAP_S:
            return False  # pages connecting in a burst share one query; a refused one is retried
        names = None
        if not full:
            tiled = {n for n, t in self._tiled_at.items() if now - t < TILED_FRESH_S}
            names = sorted(self._map_layers - tiled)
            if not names:
                self._last_refresh, self._refreshed_seq = now, seq
                return False
        self._want_full = False
        self._last_refresh = now
        self.latest_queries += 1
        try:
            payload, _ = latest_reply(self._session, self.keys["latest"], layers=names, timeout_s=QUERY_TIMEOUT_S)
            gridmap = wire.decode_grid_map_msgpack(payload)
        except (ClientError, wire.WireError) as exc:
            reason = f"latest_{getattr(exc, 'reason', 'bad')}"
            self.rejected[reason] += 1
            self._log.warn(reason, f"{self.ns}: latest: {exc}")
            self._want_full = full  # retried after FULL_QUERY_GAP_S (a service with no map yet refuses)
            return False
        arrays = wire.grid_map_arrays(gridmap)
        if names is None:
            self._map_layers = set(arrays) & set(L.ALL)
        self._set_resolution(gridmap.resolution)
        window = window_from_origin((gridmap.origin.x, gridmap.origin.y), gridmap.shape, gridmap.resolution)
        if self.window is None or now - self._pose_at > POSE_FRESH_S:
            self.window = window
        for key, cells in cut_tiles(window, arrays, self.store.tile_size):
            if self.store.put(key, gridmap.seq, cells):
                changed.append(key)
        self._refreshed_seq = gridmap.seq
        return True

    def state_json(self) -> dict:
        """The page's view of this namespace (everything but the tiles), JSON-ready."""
        self.track.trim(time.monotonic())
        return {"type": "state", "ns": self.ns, "alive": self.alive,
                "window": None if self.window is None else self.window.to_json(),
                "tile_size": self.store.tile_size, "vehicle": self.vehicle, "track": self.track.to_json(),
                "status": self.status, "layers": sorted(self.store.layers()),
                "view_rejected": dict(self.rejected)}
