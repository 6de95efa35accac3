"""The wait for a late pose, on hand-made buffers and arrival times: when a cloud waits, and how long."""

from __future__ import annotations

from slopemap.core.pose import Pose, PoseBuffer
from slopemap.pipeline.pose_wait import pose_wait_ns

MS = 1_000_000
MARGIN = 20 * MS  # input.pose_wait_ms


def _buffer(*stamps_ms: int, tolerance_ms: int = 100) -> PoseBuffer:
    buf = PoseBuffer(400, tolerance_ms * MS)
    for stamp in stamps_ms:
        buf.add(Pose(stamp * MS, (0.0, 0.0, 0.0)))
    return buf


FIVE_HZ = _buffer(0, 200, 400, 600)  # a period observed: 200 ms; the max gap 600 ms
ARRIVED = [0, 200 * MS, 400 * MS, 600 * MS]  # arrivals as fast as the stamps


def test_a_cloud_newer_than_every_pose_waits_one_and_a_half_periods_and_the_margin():
    assert pose_wait_ns(700 * MS, FIVE_HZ, ARRIVED, 610 * MS, MARGIN) == 300 * MS + MARGIN


def test_a_cloud_the_newest_pose_already_places_does_not_wait():
    assert pose_wait_ns(600 * MS, FIVE_HZ, ARRIVED, 610 * MS, MARGIN) == 0


def test_a_margin_of_zero_turns_waiting_off():
    assert pose_wait_ns(700 * MS, FIVE_HZ, ARRIVED, 610 * MS, 0) == 0


def test_a_cloud_further_past_the_newest_pose_than_the_max_gap_does_not_wait():
    assert pose_wait_ns(1_201 * MS, FIVE_HZ, ARRIVED, 610 * MS, MARGIN) == 0


def test_a_stopped_pose_stream_is_not_waited_for():
    assert pose_wait_ns(700 * MS, FIVE_HZ, ARRIVED, 600 * MS + 1_000 * MS, MARGIN) == 0


def test_poses_arriving_slower_than_their_stamps_lengthen_the_wait():
    slow = [0, 400 * MS, 800 * MS, 1_200 * MS]  # a replay at half speed
    assert pose_wait_ns(700 * MS, FIVE_HZ, slow, 1_210 * MS, MARGIN) == 600 * MS + MARGIN


def test_without_an_observed_period_the_max_gap_stands_for_it():
    # One pose: no period yet, so the max gap (2 x the 100 ms tolerance) is the period.
    assert pose_wait_ns(50 * MS, _buffer(0), [0], 10 * MS, MARGIN) == 300 * MS + MARGIN


def test_after_a_reset_emptied_the_buffer_a_cloud_waits_while_poses_still_arrive():
    assert pose_wait_ns(5 * MS, _buffer(), [0], 10 * MS, MARGIN) == 300 * MS + MARGIN


def test_before_any_pose_arrived_nothing_is_waited_for():
    assert pose_wait_ns(5 * MS, _buffer(), [], 10 * MS, MARGIN) == 0
