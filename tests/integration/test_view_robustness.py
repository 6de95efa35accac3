"""`slopemap view` under bad and heavy use, with real processes: garbage on its WebSocket, 20 pages
at once, a page that never reads, and a shortened "open for an hour" (bounded memory)."""

from __future__ import annotations

import asyncio
import json
import sys
import time
from pathlib import Path

import aiohttp
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "browser"))

import svc  # noqa: E402
import viewharness as h  # noqa: E402
from slopemap.view import frames  # noqa: E402

pytestmark = pytest.mark.serial  # bounds time or rate: run with nothing beside it (Makefile, test)

TRACK_S = 2.0


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    """``(view, status_collector, drive)``: the service fed a 10 Hz simulated drive, and a view of it."""
    tmp = tmp_path_factory.mktemp("view")
    port, proc, session = h.serve(tmp / "service.log")
    view = drive = None
    try:
        statuses = svc.Collector()
        sub = session.declare_subscriber(f"{h.NS}/slope_map/status", statuses)
        view = h.ViewProcess(port, tmp / "view.log", "--set", f"view.track_s={TRACK_S}")
        drive = h.Drive(session, h.sim_frames())
        drive.start()
        assert svc.wait_for(lambda: (view.stats() or {}).get("feeds", {}).get(h.NS, {}).get("tiles", 0) > 0,
                            timeout=15), view.log_text()
        yield view, statuses, drive
        sub.undeclare()
    finally:
        h.close_all(drive, view, session, proc)


async def _page(url: str, *, layers=("slope", "lethal", "vegetation"), seconds: float = 3.0, read: bool = True):
    """A page's WebSocket: select ``layers``, then count what arrives for ``seconds``."""
    got = {"hello": 0, "state": 0, "tiles": 0, "bad_tiles": 0, "bytes": 0}
    async with aiohttp.ClientSession() as http, http.ws_connect(url + "ws", max_msg_size=0) as ws:
        await ws.send_str(json.dumps({"type": "select", "layers": list(layers)}))
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            if not read:
                await asyncio.sleep(0.1)
                continue
            try:
                msg = await ws.receive(timeout=max(0.01, deadline - time.monotonic()))
            except asyncio.TimeoutError:
                break
            if msg.type == aiohttp.WSMsgType.TEXT:
                kind = json.loads(msg.data)["type"]
                got[kind] = got.get(kind, 0) + 1
            elif msg.type == aiohttp.WSMsgType.BINARY:
                got["bytes"] += len(msg.data)
                try:
                    frames.decode_tile_msgpack(msg.data)
                    got["tiles"] += 1
                except ValueError:
                    got["bad_tiles"] += 1
            else:
                break
    return got


async def _garbage(url: str) -> list[dict]:
    """Send every kind of junk; the error replies the view sent back."""
    junk = [b"\x00\xff" * 100, "not json", "[1, 2]", '{"type": "nope"}', '{"type": "cell", "x": NaN, "y": 0}',
            '{"type": "cell", "x": "a", "y": 0}', '{"type": "select", "layers": ["nope"]}',
            '{"type": "select", "ns": "a/*"}', "[" * 3000 + "]" * 3000, "x" * 5000, '{"type": "cell"}']
    replies = []
    async with aiohttp.ClientSession() as http, http.ws_connect(url + "ws") as ws:
        for item in junk:
            await (ws.send_bytes(item) if isinstance(item, bytes) else ws.send_str(item))
        await ws.send_str(json.dumps({"type": "cell", "x": 0.0, "y": 0.0, "id": 7}))
        async for msg in ws:
            if msg.type != aiohttp.WSMsgType.TEXT:
                continue
            obj = json.loads(msg.data)
            if obj["type"] in ("error", "cell"):
                replies.append(obj)
            if obj["type"] == "cell":
                break
    # a frame far over the size limit ends only that connection
    async with aiohttp.ClientSession() as http, http.ws_connect(url + "ws") as ws:
        await ws.send_str("{" * 100_000)
        async for _ in ws:
            pass
    return replies


def test_garbage_on_the_websocket_is_refused_counted_and_the_view_stays_up(live):
    view, _, _ = live
    replies = asyncio.run(_garbage(view.url))
    reasons = [r["reason"] for r in replies if r["type"] == "error"]
    assert set(reasons) >= {"bad_json", "not_object", "unknown_type", "bad_field", "too_long"}
    assert replies[-1]["type"] == "cell" and replies[-1]["id"] == 7  # still answering on the same socket
    stats = view.stats()
    assert stats is not None and view.proc.poll() is None
    counters = stats["counters"]
    assert counters.get("requests_rejected_binary") == 1
    assert counters.get("requests_rejected_bad_field", 0) >= 4
    # a page connecting afterwards is served as usual
    got = asyncio.run(_page(view.url, seconds=2.0))
    assert got["hello"] == 1 and got["state"] >= 1 and got["tiles"] > 0 and got["bad_tiles"] == 0


def _service_times(statuses, seconds: float) -> tuple[float, float]:
    time.sleep(seconds)  # measuring: update times over a fixed stretch of drive
    p50, p95 = h.update_times(statuses)
    return p50, p95


def test_twenty_pages_at_once_keep_the_view_up_and_leave_the_service_alone(live):
    view, statuses, _ = live
    before = _service_times(statuses, 4.0)

    async def twenty():
        return await asyncio.gather(*[_page(view.url, seconds=5.0) for _ in range(20)])

    t0 = time.monotonic()
    results = asyncio.run(twenty())
    during = h.update_times(statuses)
    print(f"\nservice update p50/p95: {before[0]:.2f}/{before[1]:.2f} ms with no page, "
          f"{during[0]:.2f}/{during[1]:.2f} ms with 20 pages ({time.monotonic() - t0:.1f} s); "
          f"per page {sum(r['tiles'] for r in results) / 20:.0f} tiles, "
          f"{sum(r['bytes'] for r in results) / 20 / 5.0 / 1e3:.0f} kB/s")
    assert all(r["hello"] == 1 and r["state"] >= 1 and r["tiles"] > 0 and r["bad_tiles"] == 0 for r in results)
    assert view.proc.poll() is None and view.stats() is not None
    st = statuses.latest_status()
    assert st is not None and time.time() - (st.header.stamp.sec + st.header.stamp.nanosec * 1e-9) < 3.0


def test_an_hour_open_in_short_keeps_memory_bounded(live):
    view, _, drive = live

    async def stuck_and_reading():
        # one page never reads (its unsent tiles are a set of keys, not a queue); one reads throughout
        return await asyncio.gather(_page(view.url, seconds=8.0, read=False), _page(view.url, seconds=8.0))

    rss0 = view.stats()["rss_bytes"]
    task_results = asyncio.run(stuck_and_reading())
    stats = view.stats()
    feed = stats["feeds"][h.NS]
    print(f"\nview RSS {rss0 / 1e6:.1f} -> {stats['rss_bytes'] / 1e6:.1f} MB over 8 s with a stuck page; "
          f"track {feed['track_points']} points, {feed['tiles']} tiles held")
    assert task_results[1]["tiles"] > 0
    assert feed["track_points"] <= TRACK_S / 0.1 + 2  # track_s of points at most 10 a second
    assert feed["tiles"] <= 13 * 16  # every layer over the window and a margin, no more
    assert stats["rss_bytes"] - rss0 < 40e6
    assert drive.is_alive()


def test_the_page_icon_is_served_where_browsers_ask_for_it(live):
    import urllib.request

    view, _, _ = live
    with urllib.request.urlopen(view.url, timeout=5) as resp:
        page = resp.read().decode()
    assert '<link rel="icon" href="favicon.svg"' in page
    for path in ("favicon.ico", "favicon.svg"):
        with urllib.request.urlopen(view.url + path, timeout=5) as resp:
            assert resp.status == 200 and resp.headers["Content-Type"].startswith("image/svg+xml")
            assert resp.read().startswith(b"<svg")
