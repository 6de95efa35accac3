"""When the map must be discarded: a pose that jumps or goes back in time, a cloud that goes back.

:class:`ResetRule` only judges; the pose buffer (:class:`~slopemap.pipeline.poses.PoseTrack`) and
the pipeline act on its verdicts.
"""

from __future__ import annotations

import dataclasses
import math

from slopemap.config import ResetSection
from slopemap.core.pose import Pose


@dataclasses.dataclass(frozen=True)
class ResetRule:
    """The ``reset`` section in the units it is applied in.

    Attributes:
        backwards_ns: a stamp this much older than the newest seen, ns, means time went back (a
            replay restarted); less is merely out of order.
        pose_jump_m: consecutive poses farther apart than this, m, mean the pose source was reset.
    """

    backwards_ns: int
    pose_jump_m: float

    @classmethod
    def of(cls, reset: ResetSection) -> ResetRule:
        return cls(backwards_ns=int(round(reset.time_backwards_s * 1e9)), pose_jump_m=reset.pose_jump_m)

    def after_pose(self, newest: Pose | None, pose: Pose) -> tuple[str, str] | None:
        """``(reason, detail)`` when ``pose``, arriving after the buffered ``newest``, resets the map
        (``"time_backwards"`` or ``"pose_jump"``, and the text the log gives); None if it does not.

        A pose older than ``newest`` by less than :attr:`backwards_ns` is out of order, and not
        compared for a jump.
        """
        if newest is None:
            return None
        if pose.stamp_ns < newest.stamp_ns - self.backwards_ns:
            return "time_backwards", f"pose stamp went back {(newest.stamp_ns - pose.stamp_ns) / 1e9:.3f} s"
        if pose.stamp_ns >= newest.stamp_ns:
            jump_m = math.dist(pose.position, newest.position)
            if jump_m > self.pose_jump_m:
                return "pose_jump", f"pose jumped {jump_m:.2f} m in {(pose.stamp_ns - newest.stamp_ns) / 1e9:.3f} s"
        return None

    def cloud_went_back_ns(self, newest_ns: int | None, stamp_ns: int) -> int | None:
        """How far a cloud stamped ``stamp_ns`` went back from the newest cloud placed since the last
        reset (``newest_ns``, None: none yet), ns, when that is a reset; None when it is not."""
        if newest_ns is None or stamp_ns >= newest_ns - self.backwards_ns:
            return None
        return newest_ns - stamp_ns
