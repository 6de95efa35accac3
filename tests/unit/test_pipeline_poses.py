"""The pose track on hand-made poses and a hand-moved wall clock: buffering, the reset a pose asks
for, lookups, and the wait for a pose that has not arrived yet."""

from __future__ import annotations

import threading
import time

import pytest

from slopemap.core.pose import Pose, PoseBuffer
from slopemap.pipeline.poses import PoseTrack
from slopemap.pipeline.resets import ResetRule

pytestmark = pytest.mark.serial  # bounds time or rate: run with nothing beside it (Makefile, test)

MS = 1_000_000
S = 1_000 * MS


class Wall:
    """A wall clock moved by hand, ns."""

    def __init__(self) -> None:
        self.now_ns = 0

    def __call__(self) -> int:
        return self.now_ns


def _track(wall: Wall | None = None, margin_ms: int = 20) -> PoseTrack:
    return PoseTrack(PoseBuffer(400, 100 * MS), ResetRule(backwards_ns=S, pose_jump_m=5.0),
                     wait_margin_ns=margin_ms * MS, wall_ns=wall or Wall())


def _pose(stamp_ms: int, x_m: float = 0.0) -> Pose:
    return Pose(stamp_ms * MS, (x_m, 0.0, 0.0))


def test_an_added_pose_places_a_stamp_between_it_and_the_one_before():
    track = _track()
    assert track.add(_pose(0, x_m=0.0)) is None
    assert track.add(_pose(100, x_m=1.0)) is None
    pose, waited = track.lookup(50 * MS)
    assert pose.position[0] == 0.5 and waited is None


def test_a_jumping_pose_empties_the_buffer_and_leaves_its_reset_pending_once():
    track = _track()
    track.add(_pose(0, x_m=0.0))
    assert track.add(_pose(100, x_m=20.0)) == ("pose_jump", "pose jumped 20.00 m in 0.100 s")
    assert track.lookup(0)[0].position[0] == 20.0  # only the new pose is left
    assert track.take_reset() == "pose_jump"
    assert track.take_reset() is None


def test_clearing_forgets_every_pose():
    track = _track()
    track.add(_pose(0))
    track.clear()
    assert track.lookup(0) == (None, None)
    assert not track.has_pose_at_or_after(0)


def test_the_last_arrival_is_the_wall_clock_when_the_newest_pose_was_added():
    wall = Wall()
    track = _track(wall)
    assert track.last_arrival_ns is None
    wall.now_ns = 7 * S
    track.add(_pose(0))
    assert track.last_arrival_ns == 7 * S


def test_a_pose_at_or_after_a_stamp_is_what_a_waiting_cloud_waits_for():
    track = _track()
    track.add(_pose(100))
    assert track.has_pose_at_or_after(100 * MS)
    assert not track.has_pose_at_or_after(100 * MS + 1)


def test_a_lookup_without_wait_never_waits():
    track = _track()
    track.add(_pose(0))
    t = time.monotonic()
    assert track.lookup(50 * MS) == (Pose(50 * MS, (0.0, 0.0, 0.0)), None)  # the nearest, restamped
    assert time.monotonic() - t < 0.05


def test_a_waiting_lookup_is_woken_by_the_next_pose_and_interpolates():
    track = _track()
    track.add(_pose(0, x_m=0.0))
    later = threading.Timer(0.02, track.add, (_pose(100, x_m=1.0),))
    later.start()
    pose, arrived = track.lookup(50 * MS, wait=True)
    later.join()
    assert arrived is True and pose.position[0] == 0.5


def test_a_waiting_lookup_that_times_out_takes_what_the_buffer_gives():
    track = _track(margin_ms=1)
    track.add(_pose(0, x_m=3.0))
    t = time.monotonic()
    pose, arrived = track.lookup(50 * MS, wait=True)  # waits 1.5 x 200 ms (no period yet) + 1 ms
    assert arrived is False and pose.position[0] == 3.0  # the nearest pose, within the tolerance
    assert 0.3 <= time.monotonic() - t < 0.8


def test_the_wait_is_judged_on_the_buffer_and_arrivals_now():
    wall = Wall()
    track = _track(wall)
    for k in range(4):
        wall.now_ns = k * 200 * MS
        track.add(_pose(k * 200))
    assert track.wait_ns(700 * MS) == 300 * MS + 20 * MS
    wall.now_ns += 2 * S  # no pose for 2 s: the stream stopped
    assert track.wait_ns(700 * MS) == 0


def test_after_time_goes_back_a_cloud_waits_for_the_restarted_streams_first_pose():
    # The old stream's poses arrived long ago; the cloud that went back cleared them. The new
    # stream's first pose may reach the service just after the cloud: the cloud waits for it.
    clock = {"now": 0}
    track = PoseTrack(PoseBuffer(400, 100 * MS), ResetRule(backwards_ns=1_000 * MS, pose_jump_m=5.0),
                      wait_margin_ns=20 * MS, wall_ns=lambda: clock["now"])
    for k in range(4):
        clock["now"] = k * 50 * MS
        track.add(Pose(100_000 * MS + k * 50 * MS, (0.0, 0.0, 0.0)))
    clock["now"] = 5_000 * MS  # seconds later: the old stream has stopped
    assert track.wait_ns(0) == 0
    track.clear()
    assert track.wait_ns(0) > 0
    clock["now"] += 2_000 * MS  # and no pose came: nothing to wait for any more
    assert track.wait_ns(0) == 0


def test_before_any_pose_the_first_clouds_wait_the_margin_for_it_and_later_ones_do_not():
    # A cloud may reach the service a moment before the first pose published ahead of it; with no
    # pose period known the wait is the margin alone, so clouds without any pose are still refused
    # one by one rather than dropped behind a long wait.
    clock = {"now": 5_000 * MS}
    track = PoseTrack(PoseBuffer(400, 100 * MS), ResetRule(backwards_ns=1_000 * MS, pose_jump_m=5.0),
                      wait_margin_ns=20 * MS, wall_ns=lambda: clock["now"])
    assert track.wait_ns(0) == 0  # no cloud has asked yet
    pose, arrived = track.lookup(0, wait=True)  # the fake clock stands still: the wait times out
    assert pose is None and arrived is False
    clock["now"] += 500 * MS
    assert track.wait_ns(0) == 20 * MS
    clock["now"] += 1_000 * MS  # still no pose: a stream that never began is not waited for
    assert track.lookup(0, wait=True) == (None, None)
