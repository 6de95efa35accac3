"""The reset rule on hand-made poses and stamps: what a pose or a cloud resets the map for, and what it does not."""

from __future__ import annotations

from slopemap.config import ResetSection
from slopemap.core.pose import Pose
from slopemap.pipeline.resets import ResetRule

S = 1_000_000_000  # one second, ns
RULE = ResetRule(backwards_ns=S, pose_jump_m=5.0)


def _pose(stamp_ns: int, x_m: float = 0.0) -> Pose:
    return Pose(stamp_ns, (x_m, 0.0, 0.0))


def test_the_rule_takes_the_reset_section_in_nanoseconds_and_metres():
    assert ResetRule.of(ResetSection(time_backwards_s=1.5, pose_jump_m=3.0)) == ResetRule(1_500_000_000, 3.0)


def test_the_first_pose_never_resets():
    assert RULE.after_pose(None, _pose(10 * S, x_m=100.0)) is None


def test_a_pose_that_goes_back_more_than_the_limit_resets_for_time_backwards():
    assert RULE.after_pose(_pose(10 * S), _pose(7 * S)) == ("time_backwards", "pose stamp went back 3.000 s")


def test_a_pose_merely_out_of_order_resets_nothing_however_far_it_lies():
    assert RULE.after_pose(_pose(10 * S), _pose(10 * S - S // 2, x_m=50.0)) is None


def test_a_pose_that_jumps_farther_than_the_limit_resets_for_pose_jump():
    assert RULE.after_pose(_pose(10 * S), _pose(10 * S + S // 10, x_m=6.0)) == \
        ("pose_jump", "pose jumped 6.00 m in 0.100 s")


def test_a_pose_that_moves_within_the_limit_resets_nothing():
    assert RULE.after_pose(_pose(10 * S), _pose(11 * S, x_m=5.0)) is None


def test_a_cloud_before_any_placed_cloud_never_went_back():
    assert RULE.cloud_went_back_ns(None, 0) is None


def test_a_cloud_out_of_order_by_at_most_the_limit_did_not_go_back():
    assert RULE.cloud_went_back_ns(10 * S, 9 * S) is None


def test_a_cloud_older_than_the_limit_went_back_by_its_distance_from_the_newest():
    assert RULE.cloud_went_back_ns(10 * S, 9 * S - 1) == S + 1
