"""Input bytes to what the pipeline uses: a pose it can buffer, a cloud's bytes worth a slot.

Pure functions over the wire codecs; each refusal is a :class:`~slopemap.wire.WireError` (a
:class:`~slopemap.pipeline.errors.Rejected` for input that decodes but cannot be used), whose
reason the caller counts.
"""

from __future__ import annotations

import math
from typing import Any

from slopemap import wire
from slopemap.config import InputSection
from slopemap.core.pose import Pose
from slopemap.pipeline.errors import Rejected


def encoding_text(encoding: Any) -> str | None:
    """A Zenoh encoding (or its text, or None) as the text the decoders take; None when empty."""
    if encoding is None:
        return None
    text = str(encoding)
    return text or None


def read_pose(payload: bytes, encoding: Any, inp: InputSection, limits: wire.DecodeLimits) -> Pose:
    """The pose a payload carries, if it is one the pose buffer may hold.

    Args:
        payload: msgpack Pose, or CDR PoseStamped / Odometry (``inp.pose_type``).
        encoding: the Zenoh encoding (None: told by the first bytes).
        inp: the ``input`` section (the pose type and the map frame).
        limits: payload bounds.

    Raises:
        WireError: it does not decode; ``Rejected("wrong_frame")`` when it is not in
            ``inp.map_frame``, ``Rejected("non_finite")`` when a coordinate is NaN or infinite.
    """
    frame_id, pose = wire.decode_pose(payload, encoding_text(encoding), ros_type=inp.pose_type, limits=limits)
    if frame_id != inp.map_frame:
        raise Rejected("wrong_frame", f"pose frame_id is {frame_id!r}, expected the map frame {inp.map_frame!r}")
    if not all(math.isfinite(v) for v in (*pose.position, *pose.orientation)):
        raise Rejected("non_finite", "pose has a NaN or infinite value")
    return pose


def screen_cloud_bytes(payload: bytes, encoding: Any, limits: wire.DecodeLimits) -> None:
    """The cheap checks a cloud's bytes get before the latest-only slot: size, then a known format.

    Raises:
        WireError: ``empty`` / ``too_large`` (the payload's size), ``unknown_format``.
    """
    limits.check_payload(payload)
    wire.detect_format(payload, encoding_text(encoding))
