"""What a vehicle may do, end to end over Zenoh: planes driven through the service, the heading
and speed layers read with the client API against the closed form, the Nav2 speed mask and its
filter info decoded with rosbags."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

import svc
from slopemap.client import latest
from slopemap.wire import speed_mask
from slopemap.wire.cdr import COSTMAP_FILTER_INFO, OCCUPANCY_GRID, TYPESTORE

NS = "robot"
# Lethal raised out of the way, so the planes show the heading limits themselves.
UP_DEG, DOWN_DEG, ROLL_DEG, BINS = 25.0, 20.0, 12.0, 16
LIMITS = ["--set", f"core.traverse.max_pitch_up_deg={UP_DEG}", "--set", f"core.traverse.max_pitch_down_deg={DOWN_DEG}",
          "--set", f"core.traverse.max_roll_deg={ROLL_DEG}", "--set", f"core.traverse.heading_bins={BINS}",
          "--set", "core.lethal.lethal_slope_deg=40"]
#: A cell-heading within this of a limit (true plane) is not scored: the fused slope has small errors.
MARGIN_DEG = 1.0


def _drive(session, slope_deg: float, azimuth_deg: float, n_clouds: int = 3) -> None:
    xyz = svc.ramp_cloud(slope_deg=slope_deg, azimuth_rad=math.radians(azimuth_deg))
    for _ in range(n_clouds):
        svc.put_scan(session, NS, xyz)
        time.sleep(0.15)


def _map(session, n: int):
    def got():
        try:
            m = latest(session, f"{NS}/slope_map/latest", layers=["slope", "headings_blocked", "speed_limit"],
                       timeout_s=2.0)
        except Exception:
            return None
        return m if m.seq >= n else None
    m = svc.wait_for(got, timeout=15)
    assert m is not None, "no map"
    return m


def _closed_form(slope_deg: float, azimuth_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """``(blocked, scored)`` per bin: the closed form on the true plane, and the bins away from a limit."""
    psi = 2 * np.pi * np.arange(BINS) / BINS
    t = math.tan(math.radians(slope_deg))
    pitch = np.degrees(np.arctan(t * np.cos(psi - math.radians(azimuth_deg))))
    roll = np.degrees(np.arctan(t * np.sin(psi - math.radians(azimuth_deg))))
    blocked = (pitch > UP_DEG) | (-pitch > DOWN_DEG) | (np.abs(roll) > ROLL_DEG)
    near = np.minimum.reduce([np.abs(pitch - UP_DEG), np.abs(-pitch - DOWN_DEG), np.abs(np.abs(roll) - ROLL_DEG)])
    return blocked, near > MARGIN_DEG


@pytest.mark.parametrize("slope_deg, azimuth_deg", [(8.0, 30.0), (18.0, -120.0), (23.0, 75.0), (24.0, 160.0)])
def test_headings_and_speed_agree_with_the_closed_form_on_planes(service, slope_deg, azimuth_deg):
    _, session = service(*LIMITS)
    _drive(session, slope_deg, azimuth_deg)
    m = _map(session, 3)
    assert m.heading_bins == BINS, "the reply says how to read the bitmask"
    blocked_bits = m.layers["headings_blocked"]
    rows, cols = blocked_bits.shape
    yy, xx = np.mgrid[0:rows, 0:cols]
    x = m.origin_m[0] + (xx + 0.5) * m.resolution_m
    y = m.origin_m[1] + (yy + 0.5) * m.resolution_m
    inner = (np.abs(x) < 12) & (np.abs(y) < 12)  # the ramp is 30 m square round the vehicle
    assert np.isfinite(m.layers["slope"][inner]).all()
    want, scored = _closed_form(slope_deg, azimuth_deg)
    bits = blocked_bits[inner].astype(np.int64)
    got = (bits[:, None] >> np.arange(BINS)[None, :]) & 1 == 1
    agree = (got == want[None, :])[:, scored]
    print(f"traverse: plane {slope_deg} deg: {want.sum()} of {BINS} bins blocked, {agree.mean():.4f} of "
          f"{scored.sum()} scored bins x {bits.size} cells agree")
    assert agree.mean() >= 0.97, f"{agree.mean():.3f} of cell-headings agree"
    # the speed table at the plane's slope: [[0, 5], [10, 2.5], [16.7, 1]], held beyond
    want_speed = float(np.interp(slope_deg, [0.0, 10.0, 16.7], [5.0, 2.5, 1.0]))
    speed = m.layers["speed_limit"][inner]
    assert np.median(np.abs(speed - want_speed)) < 0.1 and np.isfinite(speed).all()
    assert np.isnan(m.layers["speed_limit"][~np.isfinite(m.layers["slope"])]).all()
    # the client reads one cell the same way
    cell = m.world_to_cell(1.0, -2.0)
    assert inner[cell]
    for k in np.flatnonzero(scored):
        assert m.allowed(cell, 2 * math.pi * k / BINS) == (not want[k]), f"bin {k}"


def test_the_speed_mask_and_filter_info_reach_nav2_decodable_and_agree_with_speed_limit(service):
    _, session = service()
    masks, infos = svc.Collector(), svc.Collector()
    subs = [session.declare_subscriber(f"{NS}/slope_map/speed_mask", masks),
            session.declare_subscriber(f"{NS}/slope_map/speed_filter_info", infos)]
    try:
        _drive(session, 12.0, 0.0, n_clouds=1)
        m = _map(session, 1)
        assert svc.wait_for(lambda: masks.items() and len(infos.items()) >= 2, timeout=5), \
            "mask or filter info missing (info every second)"
    finally:
        for sub in subs:
            sub.undeclare()
    key, payload, encoding, _ = masks.items()[-1]
    assert encoding.startswith("application/cdr")
    grid = TYPESTORE.deserialize_cdr(payload, OCCUPANCY_GRID)
    assert (grid.info.height, grid.info.width) == m.shape
    assert abs(grid.info.origin.position.x - m.origin_m[0]) < 1e-9 and grid.info.resolution == pytest.approx(0.3)
    data = np.asarray(grid.data).reshape(m.shape)
    np.testing.assert_array_equal(data, speed_mask(m.layers["speed_limit"], 5.0))  # max speed: the table's first
    info = TYPESTORE.deserialize_cdr(infos.items()[-1][1], COSTMAP_FILTER_INFO)
    assert (info.type, info.base, info.multiplier) == (1, 0.0, 1.0)
    assert info.filter_mask_topic == "/slope_map/speed_mask"  # the vehicle bridge's name of the key
    known = data >= 0
    limit = (info.base + info.multiplier * data[known]) / 100.0 * 5.0
    np.testing.assert_allclose(limit, np.maximum(m.layers["speed_limit"][known], 0.05), atol=0.025 + 1e-6)
