"""The live view follows the service through a map reset: the new map's tiles start again at a low
seq, and the page must show them, not keep the old map's."""

from __future__ import annotations

import math
import time

import svc
from slopemap.config import ServiceConfig
from slopemap.config.view import ViewSection
from slopemap.view.feed import Feed


def _slope_deg_at(feed: Feed, x_m: float, y_m: float) -> float | None:
    value = feed.store.cell_values(x_m, y_m)["values"].get("slope")
    return None if value is None else math.degrees(value)


def test_after_a_map_reset_the_view_shows_the_new_map(service):
    proc, session = service("--set", "publish.status_period_s=0.1", "--set", "publish.tile_layers=slope,lethal,cost")
    feed = Feed(session, ServiceConfig(), ViewSection(), "robot", lambda *_: None)
    try:
        t0 = time.time_ns()
        for k in range(4):  # a 10 deg ramp, well mapped
            svc.put_scan(session, "robot", svc.ramp_cloud(slope_deg=10.0, step_m=0.15), stamp_ns=t0 + k * 100_000_000)
            time.sleep(0.15)
        assert svc.wait_for(lambda: (s := _slope_deg_at(feed, 3.0, 0.0)) is not None and abs(s - 10.0) < 1.0,
                            timeout=10), proc.log_text()
        # a replay from the start: stamps 10 s back reset the map, and the new ground is 20 deg
        for k in range(2):
            svc.put_scan(session, "robot", svc.ramp_cloud(slope_deg=20.0, step_m=0.15),
                         stamp_ns=t0 - 10_000_000_000 + k * 100_000_000)
            time.sleep(0.15)
        assert svc.wait_for(lambda: (s := _slope_deg_at(feed, 3.0, 0.0)) is not None and abs(s - 20.0) < 1.0,
                            timeout=10), (_slope_deg_at(feed, 3.0, 0.0), proc.log_text())
    finally:
        feed.close()
