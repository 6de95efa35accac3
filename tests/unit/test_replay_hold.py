"""The cloud hold of the replays on a hand-fed pose track in bag time: when a held cloud is released,
and how its wait is counted."""

from __future__ import annotations

from slopemap.core.pose import Pose, PoseBuffer
from slopemap.pipeline import Counters, PoseTrack
from slopemap.pipeline.resets import ResetRule
from slopemap.recording.replay import BagClock, CloudHold

MS = 1_000_000


def _hold(counters: Counters | None = None) -> tuple[CloudHold, PoseTrack, BagClock, list[bytes]]:
    clock = BagClock()
    poses = PoseTrack(PoseBuffer(400, 100 * MS), ResetRule(backwards_ns=1_000 * MS, pose_jump_m=5.0),
                      wait_margin_ns=20 * MS, wall_ns=clock)
    released: list[bytes] = []
    return CloudHold(poses, clock, released.append, counters), poses, clock, released


def _pose_at(poses: PoseTrack, clock: BagClock, ms: int) -> None:
    """A pose stamped and read at ``ms``."""
    clock.now = ms * MS
    poses.add(Pose(ms * MS, (0.0, 0.0, 0.0)))


def test_a_cloud_the_poses_already_bracket_is_released_at_once_uncounted():
    counters = Counters()
    hold, poses, clock, released = _hold(counters)
    _pose_at(poses, clock, 0)
    _pose_at(poses, clock, 100)
    hold.add(100 * MS, 50 * MS, b"cloud")
    hold.flush(100 * MS)
    assert released == [b"cloud"] and counters.get("clouds_waited_for_pose") == 0


def test_a_cloud_newer_than_every_pose_is_held_until_the_next_pose_is_read():
    counters = Counters()
    hold, poses, clock, released = _hold(counters)
    _pose_at(poses, clock, 0)
    hold.add(10 * MS, 50 * MS, b"cloud")
    hold.flush(10 * MS)
    assert released == []
    _pose_at(poses, clock, 100)
    hold.flush(100 * MS)
    assert released == [b"cloud"] and counters.get("clouds_waited_for_pose") == 1


def test_a_held_cloud_is_released_when_its_wait_runs_out_in_bag_time():
    counters = Counters()
    hold, poses, clock, released = _hold(counters)
    _pose_at(poses, clock, 0)
    hold.add(10 * MS, 50 * MS, b"cloud")  # waits 1.5 x 200 ms (the max gap, no period yet) + 20 ms
    hold.flush(10 * MS + 320 * MS)
    assert released == []
    hold.flush(10 * MS + 320 * MS + 1)
    assert released == [b"cloud"] and counters.get("clouds_pose_wait_timeouts") == 1


def test_a_cloud_before_the_first_pose_waits_the_pose_tolerance_for_it():
    hold, poses, clock, released = _hold()
    hold.add(0, 0, b"cloud")
    hold.flush(100 * MS)
    assert released == []
    hold.flush(100 * MS + 1)
    assert released == [b"cloud"]


def test_the_end_of_the_bag_releases_every_held_cloud_in_order():
    hold, poses, clock, released = _hold()
    _pose_at(poses, clock, 0)
    hold.add(10 * MS, 50 * MS, b"first")
    hold.add(20 * MS, 60 * MS, b"second")
    hold.flush(None)
    assert released == [b"first", b"second"]
