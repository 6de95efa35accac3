"""A cloud that overtakes its pose waits briefly for it, then is interpolated, not extrapolated."""

from __future__ import annotations

import logging
import threading
import time

import numpy as np
import pytest

from slopemap.config import load
from slopemap import wire
from slopemap.core.pose import Pose
from slopemap.pipeline import Counters, Pipeline, UpdateTimes

T0 = 1_700_000_000_000_000_000
MS = 1_000_000


def _pipeline(**flags) -> tuple[Pipeline, Counters]:
    cfg = load(environ={}, flags=flags).config
    counters = Counters()
    return Pipeline(cfg, counters, UpdateTimes(), logging.getLogger("slopemap.test")), counters


def _pose(p: Pipeline, stamp: int, x: float) -> None:
    assert p.on_pose(wire.encode_pose_msgpack(Pose(stamp, (x, 0.0, 0.0)), "odom"), "application/msgpack")


def _cloud(stamp: int) -> bytes:
    g = np.arange(-3.0, 3.0, 0.1)
    x, y = (a.ravel() for a in np.meshgrid(g, g))
    return wire.encode_cloud_msgpack(np.column_stack([x, y, 0.1 * x]).astype(np.float32), None, stamp, "odom")


def test_a_cloud_newer_than_every_pose_is_interpolated_once_the_next_pose_arrives():
    p, _ = _pipeline()
    _pose(p, T0, 0.0)
    _pose(p, T0 + 100 * MS, 1.0)
    later = threading.Timer(0.01, _pose, (p, T0 + 200 * MS, 2.0))
    later.start()
    t = time.monotonic()
    snap = p.process_cloud(_cloud(T0 + 150 * MS), "application/msgpack")
    waited = time.monotonic() - t
    later.join()
    assert snap is not None
    assert snap.vehicle.position[0] == pytest.approx(1.5)  # between the poses, not the last one (1.0)
    assert waited < 0.5


def test_without_a_newer_pose_the_wait_is_bounded_and_the_nearest_pose_within_tolerance_is_used():
    p, counters = _pipeline(**{"input.pose_wait_ms": 30.0})
    _pose(p, T0, 0.0)
    t = time.monotonic()
    snap = p.process_cloud(_cloud(T0 + 50 * MS), "application/msgpack")
    waited = time.monotonic() - t
    assert snap is not None and snap.vehicle.position[0] == 0.0
    assert 0.025 <= waited < 0.5
    # A cloud beyond the tolerance of every pose is refused after the same bounded wait.
    assert p.process_cloud(_cloud(T0 + 500 * MS), "application/msgpack") is None
    assert counters.get("clouds_rejected_no_pose") == 1


def test_junk_is_refused_before_the_slot_and_counted():
    p, counters = _pipeline()
    assert not p.screen_cloud(b"\x13\x37 not a message", None)
    assert p.last_error.startswith("cloud rejected: unknown_format")
    assert not p.screen_cloud(b"", None)
    assert p.last_error.startswith("cloud rejected: empty")
    assert p.screen_cloud(_cloud(T0), "application/msgpack")
    assert counters.get("clouds_rejected_unknown_format") == 1
    assert counters.get("clouds_rejected_empty") == 1
