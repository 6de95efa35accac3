"""The live view in a real browser: `slopemap serve`, a simulated drive and `slopemap view`, then
what the page shows checked against the service's own `latest`."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

import viewharness as h
from viewharness import svc
from slopemap import render
from slopemap.client import latest

pytestmark = pytest.mark.serial  # a browser and a live service: run with nothing beside it (Makefile, test)

LETHAL_SLOPE_DEG = 16.7  # the default core.lethal.lethal_slope_deg the view draws with
DOCS_PNG = svc.REPO / "docs" / "view.png"


def _pixels(page, points):
    """RGB of the map canvas at ``points`` [(px, py)], read back in one go."""
    return page.evaluate("""(pts) => { const c = document.getElementById('map').getContext('2d');
        return pts.map(([x, y]) => Array.from(c.getImageData(x, y, 1, 1).data.slice(0, 3))); }""", points)


def _cell_px(vp, ix, iy):
    """Where the centre of lattice cell (ix, iy) must be on a north-up canvas of the page's window."""
    s = vp["scale"]
    return (int((ix - vp["ix0"] + 0.5) * s), int((vp["rows"] - (iy - vp["iy0"]) - 0.5) * s))


def _compare_with_latest(page, session, rng):
    """``(ok, detail, map)``: the canvas against ``latest`` at sampled known and unknown cells."""
    m = latest(session, f"{h.NS}/slope_map/latest", layers=["slope", "lethal", "vegetation"], timeout_s=5)
    vp = page.evaluate("window.slopemapView.viewport()")
    expected = render.colour_cells(m.layers, lethal_slope_deg=LETHAL_SLOPE_DEG)[..., ::-1]  # BGR -> RGB
    ix0, iy0 = round(m.origin_m[0] / m.resolution_m), round(m.origin_m[1] / m.resolution_m)
    rows, cols = m.shape
    rr, cc = np.mgrid[0:rows, 0:cols]
    ix, iy = ix0 + cc, iy0 + rr
    inside = (ix >= vp["ix0"]) & (ix < vp["ix0"] + vp["cols"]) & (iy >= vp["iy0"]) & (iy < vp["iy0"] + vp["rows"])
    known = np.isfinite(m.layers["slope"]) & inside
    lethal = known & (m.layers["lethal"] == 1)
    picks = [np.flatnonzero(known & ~lethal), np.flatnonzero(lethal), np.flatnonzero(~known & inside)]
    chosen = np.concatenate([rng.choice(p, size=min(len(p), n), replace=False) for p, n in zip(picks, (300, 100, 50))])
    got = np.array(_pixels(page, [_cell_px(vp, int(ix.flat[i]), int(iy.flat[i])) for i in chosen]), dtype=int)
    want = expected.reshape(-1, 3)[chosen].astype(int)
    is_known = known.flat[chosen]
    diff = np.abs(got - want).max(axis=1)
    # unknown cells: either checker colour, never anything that reads as a slope
    unknown_ok = np.isin(got[~is_known].tolist(), [render.UNKNOWN_BGR[::-1], render.UNKNOWN_ALT_BGR[::-1]]).all(axis=1)
    ok = bool((diff[is_known] <= 1).all() and unknown_ok.all() and len(picks[1]) > 0)
    return ok, (f"{int((diff[is_known] > 1).sum())}/{int(is_known.sum())} known cells off, {len(picks[1])} lethal, "
                f"{int((~unknown_ok).sum())} unknown cells not the checker, seq {m.seq}"), m


def _click_cell(page, ix, iy):
    """Click lattice cell (ix, iy) where the page draws it; the cell panel's text once it shows
    that cell (retried: the window may move by a cell between reading it and clicking)."""
    box = page.locator("#overlay").bounding_box()
    for _ in range(5):
        px, py = _cell_px(page.evaluate("window.slopemapView.viewport()"), ix, iy)
        page.mouse.click(box["x"] + px, box["y"] + py)
        try:
            page.wait_for_function(f"document.querySelector('#cell').textContent.includes('(cell {ix}, {iy})')",
                                   timeout=2000)
            return page.text_content("#cell")
        except Exception:  # noqa: BLE001 - Playwright's TimeoutError; clicked a neighbour, try again
            continue
    raise AssertionError(f"the page never showed cell ({ix}, {iy}): {page.text_content('#cell')}")


def test_page_shows_the_service_map_live(browser, tmp_path):
    frames = h.sim_frames()
    port, proc, session = h.serve(tmp_path / "service.log")
    view = None
    drive = None
    page = None
    try:
        view = h.ViewProcess(port, tmp_path / "view.log")
        page = browser.new_page(viewport={"width": 1280, "height": 860})
        errors: list[str] = []
        page.on("pageerror", lambda exc: errors.append(str(exc)))
        page.goto(view.url)
        drive = h.Drive(session, frames)
        drive.start()

        # the processed counter rises while the drive runs
        page.wait_for_function("Number(document.getElementById('st-processed').textContent) > 0", timeout=15000)
        first = int(page.text_content("#st-processed"))
        page.wait_for_function(f"Number(document.getElementById('st-processed').textContent) > {first}",
                               timeout=10000)
        # frame time of the whole window redrawn at the map's rate (167 x 167 at 10 Hz)
        page.evaluate("window.__f0 = window.slopemapView.stats().frames")
        time.sleep(3.0)  # measuring: a fixed window of drive time
        stats = page.evaluate("window.slopemapView.stats()")
        vp = page.evaluate("window.slopemapView.viewport()")
        print(f"\npage frame time, {vp['rows']}x{vp['cols']} cells at scale {vp['scale']}: p50 "
              f"{stats['frame_ms_p50']:.2f} ms, p95 {stats['frame_ms_p95']:.2f} ms, max {stats['frame_ms_max']:.2f} ms "
              f"over {stats['frames']} frames ({stats['frames'] - page.evaluate('window.__f0')} in 3 s of 10 Hz drive)")
        assert (vp["rows"], vp["cols"]) == (167, 167)
        page.screenshot(path=str(tmp_path / "driving.png"))
        if os.environ.get("VIEW_DOCS_SCREENSHOT") == "1":
            page.screenshot(path=str(DOCS_PNG))

        # the map on the canvas is latest's, cell for cell, north up
        drive.stop()
        rng = np.random.default_rng(1)
        ok, detail, m = False, "", None
        deadline = time.monotonic() + 10
        while not ok and time.monotonic() < deadline:
            ok, detail, m = _compare_with_latest(page, session, rng)
        assert ok, detail

        # a click on a known cell shows its slope, as latest has it; unknown is said as such
        slope = m.layers["slope"]
        ix0, iy0 = round(m.origin_m[0] / m.resolution_m), round(m.origin_m[1] / m.resolution_m)
        interior = np.zeros(slope.shape, bool)
        interior[10:-10, 10:-10] = True  # the page's window may differ from latest's by a cell
        row, col = np.argwhere(np.isfinite(slope) & (slope > 0.05) & interior)[0]
        text = _click_cell(page, ix0 + col, iy0 + row)
        shown = float(page.get_attribute("#cell td[data-layer=slope]", "data-value"))
        assert np.float32(shown) == slope[row, col], (shown, float(slope[row, col]), text)
        assert "rad" in text and "deg" in text
        r_u, c_u = np.argwhere(~np.isfinite(slope) & interior)[0]
        _click_cell(page, ix0 + c_u, iy0 + r_u)
        assert "unknown" in page.text_content("#cell td[data-layer=slope]")

        # the drive has stopped: the STALE banner comes up
        page.wait_for_selector("#stale:not([hidden])", timeout=10000)
        page.screenshot(path=str(tmp_path / "stale.png"))

        # the service is killed: "service gone"; it comes back: recovered
        proc.close()
        page.wait_for_selector("#gone:not([hidden])", timeout=15000)
        page.screenshot(path=str(tmp_path / "gone.png"))
        proc = h.start_service(port, tmp_path / "service-2.log")
        page.wait_for_selector("#gone", state="hidden", timeout=30000)
        drive = h.Drive(session, frames)
        drive.start()
        page.wait_for_function("Number(document.getElementById('st-processed').textContent) > 0 && "
                               "document.getElementById('stale').hidden", timeout=20000)
        page.screenshot(path=str(tmp_path / "recovered.png"))
        # what the page holds stays bounded: the window's tiles of the layers drawn, a capped track
        held = page.evaluate("window.slopemapView.stats()")
        assert held["tiles_held"] <= 3 * 16 and held["bad_frames"] == 0, held
        assert view.proc.poll() is None, view.log_text()
        assert not errors, errors
    finally:
        h.close_all(drive, page, view, session, proc)


def test_the_page_colours_slopes_with_the_services_threshold_not_the_viewers(browser, tmp_path):
    # The viewer reads the default config (16.7 deg); the service decides lethal at 25 deg.
    port, proc, session = h.serve(tmp_path / "service.log", "--set", "core.lethal.lethal_slope_deg=25")
    view = drive = page = None
    try:
        view = h.ViewProcess(port, tmp_path / "view.log")
        page = browser.new_page(viewport={"width": 1280, "height": 860})
        page.goto(view.url)
        drive = h.Drive(session, h.sim_frames())
        drive.start()
        page.wait_for_function("document.getElementById('legend').textContent.includes('25.0 deg and steeper')",
                               timeout=15000)
    finally:
        h.close_all(drive, page, view, session, proc)
