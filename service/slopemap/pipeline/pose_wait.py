"""How long a cloud newer than every pose waits for the next one, so it is interpolated.

A cloud can overtake the pose published after it: a large sample is delivered ahead of small ones,
and a slow pose stream (5 Hz odometry) publishes the next pose up to a period after the cloud.
Waiting a little turns an extrapolation from the newest pose into an interpolation.
"""

from __future__ import annotations

from collections.abc import Sequence

from slopemap.core.pose import PoseBuffer, median_gap_ns

#: Poses count as still arriving (worth waiting for) if one arrived this recently, ns, or within
#: FLOWING_PERIODS observed pose periods when that is longer (a slow stream).
POSES_FLOWING_NS = 1_000_000_000
FLOWING_PERIODS = 2
#: A cloud newer than every pose waits at most this many observed pose periods (plus
#: ``input.pose_wait_ms``) for the next: the next pose is due within one period of the newest, and
#: the half period is slack for a stream whose gaps vary.
WAIT_PERIODS = 1.5


def pose_wait_ns(stamp_ns: int, poses: PoseBuffer, arrivals_ns: Sequence[int], now_ns: int, margin_ns: int) -> int:
    """How long a cloud stamped ``stamp_ns`` waits now for a pose at or after its stamp, ns (0: not at all).

    It waits only when it is newer than every buffered pose (or the buffer is empty, as after a
    reset), the next pose could still bracket it (it is at most ``poses.max_gap_ns`` past the
    newest) and poses are still arriving (the newest arrival is within ``max(1 s, 2 periods)`` of
    ``now_ns``); then for ``1.5 x the pose period + margin_ns``. The period is the observed gap
    between pose stamps (the max gap until one is observed), or between their arrivals when that
    is longer: a stream can arrive slower than its stamps say (a replay below real time).

    Args:
        stamp_ns: the cloud's stamp, ns.
        poses: the buffered poses (read only).
        arrivals_ns: wall-clock arrivals of the newest poses, ascending, ns.
        now_ns: the wall clock now, ns.
        margin_ns: ``input.pose_wait_ms`` in ns; 0 turns waiting off.
    """
    latest = poses.latest
    if margin_ns <= 0 or (latest is not None and stamp_ns <= latest.stamp_ns):
        return 0
    max_gap_ns = poses.max_gap_ns
    if latest is not None and stamp_ns - latest.stamp_ns > max_gap_ns:
        return 0  # no next pose could bracket it; waiting would only hold up the clouds behind it
    period_ns = max(poses.period_ns or max_gap_ns, median_gap_ns(list(arrivals_ns)) or 0)
    if not arrivals_ns or now_ns - arrivals_ns[-1] >= max(POSES_FLOWING_NS, FLOWING_PERIODS * period_ns):
        return 0  # the pose stream has stopped: nothing to wait for
    return int(WAIT_PERIODS * period_ns) + margin_ns
