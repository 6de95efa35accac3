"""A cloud that overtakes its pose waits for it, then is interpolated, not extrapolated; a pose gap
is bridged up to the max gap, which follows the observed pose period unless set."""

from __future__ import annotations

import logging
import threading
import time

import numpy as np
import pytest

from slopemap.config import load
from slopemap import wire
from slopemap.core.pose import Pose, interpolate, yaw_quaternion
from slopemap.pipeline import Counters, Pipeline, UpdateTimes

pytestmark = pytest.mark.serial  # bounds time or rate: run with nothing beside it (Makefile, test)

T0 = 1_700_000_000_000_000_000
MS = 1_000_000


class FakeWall:
    """The pipeline's wall clock, moved by hand: poses count as still arriving until it is moved on."""

    def __init__(self) -> None:
        self.now_ns = T0

    def __call__(self) -> int:
        return self.now_ns


def _pipeline(wall_ns=time.time_ns, **flags) -> tuple[Pipeline, Counters]:
    # The numpy kernels: the waits are timed, and a first compiled update would load numba in them.
    cfg = load(environ={}, flags={"compute.kernels": "numpy", **flags}).config
    counters = Counters()
    return Pipeline(cfg, counters, UpdateTimes(), logging.getLogger("slopemap.test"), wall_ns=wall_ns), counters


def _pose(p: Pipeline, stamp: int, x: float, yaw_rad: float = 0.0) -> Pose:
    pose = Pose(stamp, (x, 0.5 * x, 0.0), yaw_quaternion(yaw_rad))
    assert p.on_pose(wire.encode_pose_msgpack(pose, "odom"), "application/msgpack")
    return pose


def _stream(p: Pipeline, hz: float, count: int, start_ns: int = T0) -> list[Pose]:
    """``count`` poses at ``hz`` from ``start_ns``, the vehicle at 3 m/s turning at 0.5 rad/s."""
    period_ns = int(round(1e9 / hz))
    return [_pose(p, start_ns + k * period_ns, 3.0 * k / hz, 0.5 * k / hz) for k in range(count)]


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
    # No period observed yet: the max gap (2 x 100 ms) stands for it, 1.5 x 200 ms + 30 ms.
    assert 0.33 <= waited < 0.33 + 0.5
    assert counters.get("clouds_pose_wait_timeouts") == 1
    # A cloud further past the newest pose than the max gap could not be bracketed by the next
    # pose: it is refused at once rather than holding up the clouds behind it.
    t = time.monotonic()
    assert p.process_cloud(_cloud(T0 + 500 * MS), "application/msgpack") is None
    assert time.monotonic() - t < 0.025
    assert counters.get("clouds_rejected_no_pose") == 1
    assert counters.get("clouds_pose_wait_timeouts") == 1


def test_a_cloud_ahead_of_a_5_hz_pose_stream_waits_for_the_next_pose_and_is_interpolated():
    wall = FakeWall()
    p, counters = _pipeline(wall)
    poses = _stream(p, 5.0, 4)  # 200 ms apart: the next pose is due 100 ms after this cloud
    stamp = poses[-1].stamp_ns + 100 * MS
    after = Pose(poses[-1].stamp_ns + 200 * MS, (2.4, 1.2, 0.0), yaw_quaternion(0.4))
    later = threading.Timer(0.1, p.on_pose, (wire.encode_pose_msgpack(after, "odom"), "application/msgpack"))
    later.start()
    snap = p.process_cloud(_cloud(stamp), "application/msgpack")
    later.join()
    assert snap is not None and counters.get("clouds_waited_for_pose") == 1
    want = interpolate(poses[-1], after, stamp)
    assert snap.vehicle.position == pytest.approx(want.position, abs=1e-9)
    assert snap.vehicle.orientation == pytest.approx(want.orientation, abs=1e-9)


def test_the_wait_follows_the_observed_pose_period_and_ends_when_poses_stop():
    wall = FakeWall()
    slow, _ = _pipeline(wall)
    newest = _stream(slow, 5.0, 4)[-1].stamp_ns
    assert slow.pose_wait_ns(newest + 100 * MS) == 300 * MS + 20 * MS  # 1.5 periods + input.pose_wait_ms
    assert slow.pose_wait_ns(newest) == 0  # the newest pose itself places it
    wall.now_ns += 2_000_000_000  # no pose for 2 s: the stream has stopped
    assert slow.pose_wait_ns(newest + 100 * MS) == 0
    fast, _ = _pipeline(FakeWall())
    newest = _stream(fast, 50.0, 10)[-1].stamp_ns
    assert fast.pose_wait_ns(newest + 10 * MS) == 30 * MS + 20 * MS
    # Poses arriving slower than their stamps say (a replay at half speed): the arrivals rule.
    wall = FakeWall()
    replayed, _ = _pipeline(wall)
    for k in range(4):
        _pose(replayed, T0 + k * 200 * MS, 0.6 * k)
        wall.now_ns += 400 * MS
    assert replayed.pose_wait_ns(T0 + 700 * MS) == 600 * MS + 20 * MS
    off, _ = _pipeline(FakeWall(), **{"input.pose_wait_ms": 0.0})
    newest = _stream(off, 5.0, 4)[-1].stamp_ns
    assert off.pose_wait_ns(newest + 100 * MS) == 0


def test_a_cloud_far_from_every_pose_is_refused_as_no_pose_without_waiting():
    p, counters = _pipeline(FakeWall())
    poses = _stream(p, 5.0, 6)
    t = time.monotonic()
    assert p.process_cloud(_cloud(poses[-1].stamp_ns + 2_000 * MS), "application/msgpack") is None
    assert p.process_cloud(_cloud(poses[0].stamp_ns - 150 * MS), "application/msgpack") is None
    assert time.monotonic() - t < 0.025
    assert counters.get("clouds_rejected_no_pose") == 2
    assert counters.get("clouds_pose_wait_timeouts") == 0


def test_a_gap_longer_than_the_derived_max_gap_is_not_bridged():
    p, counters = _pipeline(FakeWall())
    poses = _stream(p, 5.0, 6)  # the max gap: max(2 x 100 ms, 3 x 200 ms) = 600 ms
    resumed = _pose(p, poses[-1].stamp_ns + 1_000 * MS, poses[-1].position[0] + 3.0)  # then none for 1 s
    assert p.process_cloud(_cloud(poses[-1].stamp_ns + 500 * MS), "application/msgpack") is None
    assert counters.get("clouds_rejected_no_pose") == 1
    # Within the tolerance of an end of the gap, that end alone places the cloud.
    snap = p.process_cloud(_cloud(resumed.stamp_ns - 80 * MS), "application/msgpack")
    assert snap is not None and snap.vehicle.position == pytest.approx(resumed.position)
    assert counters.get("map_resets") == 0


def test_the_derived_max_gap_follows_the_observed_pose_period():
    # 2 Hz poses: 500 ms apart, past the old limit of twice the tolerance (200 ms), bridged now.
    p, _ = _pipeline(FakeWall())
    poses = _stream(p, 2.0, 5)
    stamp = poses[2].stamp_ns + 250 * MS
    snap = p.process_cloud(_cloud(stamp), "application/msgpack")
    assert snap is not None
    assert snap.vehicle.position == pytest.approx(interpolate(poses[2], poses[3], stamp).position)
    # 50 Hz poses with one 500 ms dropout: 3 periods is 60 ms, so twice the tolerance (200 ms) rules.
    p, counters = _pipeline(FakeWall())
    poses = _stream(p, 50.0, 20)
    _pose(p, poses[-1].stamp_ns + 500 * MS, poses[-1].position[0] + 1.5)
    assert p.process_cloud(_cloud(poses[-1].stamp_ns + 250 * MS), "application/msgpack") is None
    assert counters.get("clouds_rejected_no_pose") == 1


def test_an_explicit_max_gap_is_honoured_whatever_the_pose_period():
    wide, _ = _pipeline(FakeWall(), **{"input.pose_max_gap_ms": 1_000.0})
    poses = _stream(wide, 5.0, 6)
    after = _pose(wide, poses[-1].stamp_ns + 900 * MS, poses[-1].position[0] + 2.7)  # wider than the derived 600 ms
    stamp = poses[-1].stamp_ns + 450 * MS
    snap = wide.process_cloud(_cloud(stamp), "application/msgpack")
    assert snap is not None
    assert snap.vehicle.position == pytest.approx(interpolate(poses[-1], after, stamp).position)
    narrow, counters = _pipeline(FakeWall(), **{"input.pose_max_gap_ms": 150.0, "input.pose_tolerance_ms": 50.0})
    poses = _stream(narrow, 5.0, 6)  # 200 ms apart: wider than 150 ms, so only the tolerance places
    assert narrow.process_cloud(_cloud(poses[2].stamp_ns + 100 * MS), "application/msgpack") is None
    snap = narrow.process_cloud(_cloud(poses[3].stamp_ns + 40 * MS), "application/msgpack")
    assert snap is not None and snap.vehicle.position == pytest.approx(poses[3].position)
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


def test_after_a_reset_a_cloud_that_overtook_the_first_pose_of_the_new_time_waits_for_it():
    """A replay restarted: its first cloud goes back in time, which empties the pose buffer, and
    may be delivered before the first pose of the new time."""
    p, counters = _pipeline(FakeWall())
    before = _stream(p, 10.0, 4, start_ns=T0 + 100_000 * MS)
    assert p.process_cloud(_cloud(before[-1].stamp_ns), "application/msgpack") is not None
    first = Pose(T0, (0.0, 0.0, 0.0))
    later = threading.Timer(0.05, p.on_pose, (wire.encode_pose_msgpack(first, "odom"), "application/msgpack"))
    later.start()
    snap = p.process_cloud(_cloud(T0), "application/msgpack")
    later.join()
    assert snap is not None and snap.vehicle.position == first.position
    assert counters.get("map_resets_time_backwards") == 1
    assert counters.get("clouds_waited_for_pose") == 1
