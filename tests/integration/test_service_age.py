"""The latest map and the status say how old the data behind them is, and when it has gone stale."""

from __future__ import annotations

import time

import svc
from slopemap import wire
from slopemap.core import layers
from test_service_map import NS, _drive_ramp, _latest


def test_latest_and_status_carry_the_map_age_and_turn_stale(service):
    proc, session = service("--set", "publish.stale_after_s=1.0", "--set", "publish.status_period_s=0.1")
    status = svc.Collector()
    sub = session.declare_subscriber(f"{NS}/slope_map/status", status)  # noqa: F841
    _drive_ramp(session, n_clouds=2, period_s=0.05)
    # both clouds mapped before the first look, so that the map cannot move on between the two looks
    st = svc.wait_for(lambda: (s := status.latest_status()) and s.map_stale is False
                      and s.counters["clouds_processed"] == 2 and s, timeout=5)
    assert st and st.map_age_s is not None and st.map_age_s < 1.0, proc.log_text()
    fresh = wire.decode_grid_map_msgpack(_latest(session).payload.to_bytes())
    assert fresh.stale is False and 0.0 <= fresh.age_s < 1.0
    assert layers.is_known(layers.COST, wire.grid_map_arrays(fresh)[layers.COST]).any()

    time.sleep(1.3)  # no clouds: past the limit
    old = wire.decode_grid_map_msgpack(_latest(session).payload.to_bytes())
    assert old.stale is True and old.age_s > 1.0
    assert not layers.is_known(layers.COST, wire.grid_map_arrays(old)[layers.COST]).any()  # never old "free" cells
    assert old.seq == fresh.seq
    st = svc.wait_for(lambda: (s := status.latest_status()) and s.map_stale and s, timeout=5)
    assert st and st.map_age_s > 1.0
