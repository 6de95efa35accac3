"""The cloud hold of the replays on a hand-fed pose track in bag time: when a held cloud is released,
and how its hold is counted."""

from __future__ import annotations

from slopemap.core.pose import Pose, PoseBuffer
from slopemap.pipeline import CloudInput, Counters, PoseTrack
from slopemap.pipeline.resets import ResetRule
from slopemap.recording.replay import BagClock, CloudHold

MS = 1_000_000
LIDAR = CloudInput(name="lidar", key="robot/lidar", kind="raw")


def _hold(counters: Counters | None = None) -> tuple[CloudHold, PoseTrack, BagClock, list[tuple[bytes, str]]]:
    clock = BagClock()
    # Tolerance 100 ms: the widest gap interpolated is 200 ms until a pose period is observed.
    poses = PoseTrack(PoseBuffer(400, 100 * MS), ResetRule(backwards_ns=1_000 * MS, pose_jump_m=5.0),
                      wait_margin_ns=20 * MS, wall_ns=clock)
    released: list[tuple[bytes, str]] = []
    return CloudHold(poses, lambda raw, source: released.append((raw, source.name)), counters), poses, clock, released


def _pose_at(poses: PoseTrack, clock: BagClock, ms: int) -> None:
    """A pose stamped and read at ``ms``."""
    clock.now = ms * MS
    poses.add(Pose(ms * MS, (0.0, 0.0, 0.0)))


def test_a_cloud_the_poses_already_bracket_is_released_at_once_uncounted():
    counters = Counters()
    hold, poses, clock, released = _hold(counters)
    _pose_at(poses, clock, 0)
    _pose_at(poses, clock, 100)
    hold.add(100 * MS, 50 * MS, b"cloud", LIDAR)
    hold.flush(100 * MS)
    assert released == [(b"cloud", "lidar")] and counters.get("clouds_waited_for_pose") == 0


def test_a_cloud_newer_than_every_pose_is_held_until_the_next_pose_is_read():
    counters = Counters()
    hold, poses, clock, released = _hold(counters)
    _pose_at(poses, clock, 0)
    hold.add(10 * MS, 50 * MS, b"cloud", LIDAR)
    hold.flush(10 * MS)
    assert released == []
    _pose_at(poses, clock, 100)
    hold.flush(100 * MS)
    assert released == [(b"cloud", "lidar")] and counters.get("clouds_waited_for_pose") == 1


def test_a_pose_logged_long_after_its_cloud_still_places_it():
    # A recorder that logs odometry late: the pose for the cloud comes 180 ms of bag time after it,
    # longer than the live service would wait at real time, shorter than the widest gap.
    hold, poses, clock, released = _hold()
    _pose_at(poses, clock, 0)
    hold.add(100 * MS, 100 * MS, b"cloud", LIDAR)
    hold.flush(270 * MS)
    assert released == []
    _pose_at(poses, clock, 100)
    hold.flush(280 * MS)
    assert released == [(b"cloud", "lidar")]


def test_a_held_cloud_is_released_when_no_pose_can_bracket_it_any_more():
    counters = Counters()
    hold, poses, clock, released = _hold(counters)
    _pose_at(poses, clock, 0)
    hold.add(10 * MS, 50 * MS, b"cloud", LIDAR)  # no pose after it within the widest gap, 200 ms
    hold.flush(50 * MS + 200 * MS)
    assert released == []
    hold.flush(50 * MS + 200 * MS + 1)
    assert released == [(b"cloud", "lidar")] and counters.get("clouds_pose_wait_timeouts") == 1


def test_a_cloud_before_the_first_pose_waits_for_it():
    hold, poses, clock, released = _hold()
    hold.add(0, 0, b"cloud", LIDAR)
    hold.flush(100 * MS)
    assert released == []
    _pose_at(poses, clock, 0)
    hold.flush(101 * MS)
    assert released == [(b"cloud", "lidar")]


def test_a_cloud_waits_behind_the_held_cloud_before_it():
    hold, poses, clock, released = _hold()
    _pose_at(poses, clock, 0)
    hold.add(10 * MS, 50 * MS, b"first", LIDAR)
    hold.add(20 * MS, 0, b"second", CloudInput(name="front", key="robot/front"))  # bracketed already
    hold.flush(20 * MS)
    assert released == []
    _pose_at(poses, clock, 100)
    hold.flush(100 * MS)
    assert released == [(b"first", "lidar"), (b"second", "front")]


def test_the_end_of_the_bag_releases_every_held_cloud_in_order():
    counters = Counters()
    hold, poses, clock, released = _hold(counters)
    _pose_at(poses, clock, 0)
    hold.add(10 * MS, 50 * MS, b"first", LIDAR)
    hold.add(20 * MS, 60 * MS, b"second", LIDAR)
    hold.flush(20 * MS)
    hold.flush(None)
    assert [raw for raw, _ in released] == [b"first", b"second"]
    assert counters.get("clouds_pose_wait_timeouts") == 1  # the first was held; the second never judged
