"""The page's web server (aiohttp): one page, its script, and a WebSocket per page.

Each page picks a namespace and the layers it draws; it then gets its namespace's state as JSON
(window, vehicle, track, Status, liveliness, at most ``view.max_rate_hz`` a second) and the
tiles of its layers as binary frames (:mod:`slopemap.view.frames`), each only when its cells
changed. A page that reads slowly gets fewer updates, never a queue: what it has not been sent
is a set of tile keys, and the newest cells of each are sent when it is ready.
"""

from __future__ import annotations

import asyncio
import collections
import importlib.resources
import json
import logging
import time

import psutil
import zenoh
from aiohttp import WSMsgType, web

from slopemap import wire
from slopemap.config import ServiceConfig, ViewSection
from slopemap.view import palette
from slopemap.view.feed import Feed, RateLimitedLog
from slopemap.view.frames import MAX_REQUEST_BYTES, BadRequest, parse_request
from slopemap.view.model import TileKey

log = logging.getLogger("slopemap.view")
#: Most namespaces watched at once (each costs four subscriptions and a thread).
MAX_FEEDS = 16
ASSETS = ("index.html", "view.js", "view.css")
_CONTENT_TYPES = {"html": "text/html", "js": "text/javascript", "css": "text/css"}
#: The page's icon (a slope over a lethal red cell), SVG; also served on /favicon.ico, which
#: browsers ask for whatever the page links.
FAVICON_SVG = ('<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 16 16">'
               '<rect width="16" height="16" rx="2" fill="#3a3f44"/>'
               '<path d="M1 14 L10 5 L15 5 L15 14 Z" fill="#b9bec4"/>'
               '<rect x="10" y="5" width="5" height="9" fill="#d62728"/></svg>')


class Page:
    """One connected page: what it wants and what it has not been sent yet."""

    def __init__(self, ws: web.WebSocketResponse, ns: str) -> None:
        self.ws = ws
        self.ns = ns
        self.layers: set[str] = set()
        self.dirty: dict[TileKey, None] = {}  # ordered set
        self.state_dirty = True
        self.wake = asyncio.Event()
        self.send_lock = asyncio.Lock()
        self.frames_sent = 0
        self.bytes_sent = 0

    def mark(self, keys: list[TileKey], state: bool) -> None:
        for key in keys:
            if key[0] in self.layers:
                self.dirty[key] = None
        self.state_dirty |= state
        if self.dirty or self.state_dirty:
            self.wake.set()


class ViewServer:
    """The pages of one ``slopemap view`` process over one Zenoh session: ``cfg`` is the service's
    configuration (its keys, stale limit and lethal threshold), ``view`` the view's own ``[view]`` table."""

    def __init__(self, session: zenoh.Session, cfg: ServiceConfig, view: ViewSection) -> None:
        self.session = session
        self.cfg = cfg
        self.view = view
        self.feeds: dict[str, Feed] = {}
        self.pages: set[Page] = set()
        self.counters: collections.Counter[str] = collections.Counter()
        self.namespaces: set[str] = set()
        self._log = RateLimitedLog(cfg.log.rate_limit_s)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._discovery = None
        self._period_s = 1.0 / view.max_rate_hz
        self._hello = json.dumps(palette.hello(cfg.core.lethal.lethal_slope_deg,
                                               stale_after_s=cfg.publish.stale_after_s,
                                               track_s=view.track_s, max_rate_hz=view.max_rate_hz))
        self._started_s = time.monotonic()
        root = importlib.resources.files("slopemap.view") / "assets"
        self._assets = {name: (root / name).read_text(encoding="utf-8") for name in ASSETS}

    # --- Zenoh side --------------------------------------------------------------------------------
    def start(self) -> None:
        """Watch the configured namespace, and find the others (``*`` for ``{ns}`` in keys.alive)."""
        self._loop = asyncio.get_running_loop()
        self.feed(self.cfg.keys.ns)
        parts = self.cfg.keys.alive.split("/")
        if parts.count("{ns}") == 1 and "{" not in self.cfg.keys.alive.replace("{ns}", ""):
            index = parts.index("{ns}")
            pattern = "/".join("*" if p == "{ns}" else p for p in parts)

            def found(sample: zenoh.Sample) -> None:
                chunks = str(sample.key_expr).split("/")
                if len(chunks) == len(parts):
                    self._call(self._found_ns, chunks[index], sample.kind == zenoh.SampleKind.PUT)
            self._discovery = self.session.liveliness().declare_subscriber(pattern, found, history=True)

    def _call(self, fn, *args) -> None:
        loop = self._loop
        if loop is not None and not loop.is_closed():
            try:
                loop.call_soon_threadsafe(fn, *args)
            except RuntimeError:  # the loop closed meanwhile
                pass

    def _found_ns(self, ns: str, up: bool) -> None:
        (self.namespaces.add if up else self.namespaces.discard)(ns)
        for page in self.pages:
            page.mark([], True)

    def feed(self, ns: str) -> Feed | None:
        if ns not in self.feeds:
            if len(self.feeds) >= MAX_FEEDS:
                return None
            self.feeds[ns] = Feed(self.session, self.cfg, self.view, ns,
                                  lambda n, k, s: self._call(self._changed, n, k, s))
        return self.feeds[ns]

    def _changed(self, ns: str, keys: list[TileKey], state: bool) -> None:
        for page in self.pages:
            if page.ns == ns:
                page.mark(keys, state)

    def close(self) -> None:
        if self._discovery is not None:
            self._discovery.undeclare()
        for feed in self.feeds.values():
            feed.close()

    # --- HTTP side --------------------------------------------------------------------------------
    def app(self) -> web.Application:
        app = web.Application()
        app.router.add_get("/", self._asset)
        for name in ASSETS:
            app.router.add_get(f"/{name}", self._asset)
        app.router.add_get("/favicon.ico", self._favicon)
        app.router.add_get("/favicon.svg", self._favicon)
        app.router.add_get("/ws", self._websocket)
        app.router.add_get("/stats", self._stats)
        return app

    async def _asset(self, request: web.Request) -> web.Response:
        name = request.path.strip("/") or "index.html"
        return web.Response(text=self._assets[name], content_type=_CONTENT_TYPES[name.rsplit(".", 1)[1]],
                            headers={"Cache-Control": "no-cache"})

    async def _favicon(self, request: web.Request) -> web.Response:
        return web.Response(text=FAVICON_SVG, content_type="image/svg+xml",
                            headers={"Cache-Control": "max-age=86400"})

    async def _stats(self, request: web.Request) -> web.Response:
        """The view's own health, JSON: pages, refusals by reason, memory."""
        feeds = {ns: {"tiles": len(f.store.keys()), "track_points": len(f.track), "rejected": dict(f.rejected),
                      "latest_queries": f.latest_queries, "alive": f.alive} for ns, f in self.feeds.items()}
        pages = [{"ns": p.ns, "layers": sorted(p.layers), "pending": len(p.dirty), "frames_sent": p.frames_sent,
                  "bytes_sent": p.bytes_sent} for p in self.pages]
        return web.json_response({"uptime_s": time.monotonic() - self._started_s, "pages": pages,
                                  "counters": dict(self.counters), "feeds": feeds,
                                  "rss_bytes": psutil.Process().memory_info().rss})

    async def _websocket(self, request: web.Request) -> web.StreamResponse:
        if len(self.pages) >= self.view.max_clients:
            self.counters["pages_refused_too_many"] += 1
            return web.Response(status=503, text="too many pages connected")
        ws = web.WebSocketResponse(heartbeat=10.0, max_msg_size=MAX_REQUEST_BYTES * 4)
        await ws.prepare(request)
        page = Page(ws, self.cfg.keys.ns)
        self.pages.add(page)
        self.counters["pages_connected"] += 1
        sender = asyncio.create_task(self._send_loop(page))
        try:
            await ws.send_str(self._hello)
            async for msg in ws:
                if msg.type == WSMsgType.TEXT:
                    await self._request(page, msg.data)
                elif msg.type == WSMsgType.BINARY:
                    self._refuse("binary", "a page sent binary data")
                elif msg.type == WSMsgType.ERROR:
                    self._refuse("ws_error", f"WebSocket error: {ws.exception()}")
        except (ConnectionError, asyncio.CancelledError):
            pass
        finally:
            self.pages.discard(page)
            sender.cancel()
        return ws

    def _refuse(self, reason: str, text: str) -> None:
        self.counters[f"requests_rejected_{reason}"] += 1
        self._log.warn(f"request_{reason}", f"refused a page's request: {text}")

    async def _request(self, page: Page, text: str) -> None:
        try:
            req = parse_request(text)
        except BadRequest as exc:
            self._refuse(exc.reason, str(exc))
            await self._send_json(page, {"type": "error", "reason": exc.reason, "text": str(exc)})
            return
        if req["type"] == "select":
            ns = req["ns"] or page.ns
            feed = self.feed(ns)
            if feed is None:
                self._refuse("too_many_namespaces", f"more than {MAX_FEEDS} namespaces")
                return
            page.ns, page.layers = ns, set(req["layers"])
            page.dirty = dict.fromkeys(feed.store.keys(page.layers))
            feed.request_full()
            page.mark([], True)
        else:
            feed = self.feeds[page.ns]
            reply = feed.store.cell_values(req["x"], req["y"])
            await self._send_json(page, {"type": "cell", "id": req["id"], "x": req["x"], "y": req["y"], **reply})

    async def _send_json(self, page: Page, obj: dict) -> None:
        async with page.send_lock:
            await page.ws.send_str(json.dumps(obj, allow_nan=False, default=str))

    async def _send_loop(self, page: Page) -> None:
        """Send what changed, at most ``view.max_rate_hz`` batches a second."""
        loop = asyncio.get_running_loop()
        next_s = 0.0
        try:
            while not page.ws.closed:
                await page.wake.wait()
                page.wake.clear()
                wait = next_s - loop.time()
                if wait > 0:
                    await asyncio.sleep(wait)
                next_s = loop.time() + self._period_s
                feed = self.feeds.get(page.ns)
                if feed is None:
                    continue
                if page.state_dirty:
                    page.state_dirty = False
                    state = feed.state_json()
                    state["namespaces"] = sorted(self.namespaces | {page.ns})
                    state["view_counters"] = dict(self.counters)
                    await self._send_json(page, wire.json_safe(state))
                keys, page.dirty = list(page.dirty), {}
                for key in keys:
                    frame = feed.store.frame(key)
                    if frame is None:
                        continue
                    async with page.send_lock:
                        await page.ws.send_bytes(frame)
                    page.frames_sent += 1
                    page.bytes_sent += len(frame)
                if keys:
                    await self._send_json(page, {"type": "batch", "tiles": len(keys)})
        except (ConnectionError, RuntimeError, asyncio.CancelledError):
            pass


async def serve(server: ViewServer, host: str, port: int, stop: asyncio.Event, ready=None) -> None:
    """Run the pages on ``host:port`` until ``stop`` is set; ``ready(url)`` once listening."""
    server.start()
    runner = web.AppRunner(server.app(), access_log=None)
    await runner.setup()
    site = web.TCPSite(runner, host, port)
    await site.start()
    try:
        if ready is not None:
            ready(f"http://{host}:{port}/")
        await stop.wait()
    finally:
        await runner.cleanup()
        server.close()
