"""Pose bytes to a usable pose, and a cloud's bytes screened, on hand-made payloads."""

from __future__ import annotations

import numpy as np
import pytest

from slopemap import wire
from slopemap.config import InputSection
from slopemap.core.pose import Pose
from slopemap.pipeline.decode import encoding_text, read_pose, screen_cloud_bytes
from slopemap.wire import WireError

INPUT = InputSection()  # map frame odom
LIMITS = wire.DecodeLimits(max_points=10, max_payload_bytes=4096)
POSE = Pose(1_000, (1.0, 2.0, 0.0))


def _reason(call, *args) -> str:
    with pytest.raises(WireError) as info:
        call(*args)
    return info.value.reason


def test_an_empty_encoding_is_no_encoding():
    assert encoding_text("") is None and encoding_text(None) is None
    assert encoding_text("application/msgpack") == "application/msgpack"


def test_a_pose_in_the_map_frame_is_read_as_sent():
    assert read_pose(wire.encode_pose_msgpack(POSE, "odom"), "application/msgpack", INPUT, LIMITS) == POSE


def test_a_cdr_pose_is_told_by_its_first_bytes():
    assert read_pose(wire.encode_pose_cdr(POSE, "odom"), None, INPUT, LIMITS).position == POSE.position


def test_a_pose_in_another_frame_is_refused_as_wrong_frame():
    assert _reason(read_pose, wire.encode_pose_msgpack(POSE, "map"), None, INPUT, LIMITS) == "wrong_frame"


def test_a_pose_with_a_nan_is_refused_as_non_finite():
    bad = Pose(1_000, (float("nan"), 0.0, 0.0))
    assert _reason(read_pose, wire.encode_pose_msgpack(bad, "odom"), None, INPUT, LIMITS) == "non_finite"


def test_bytes_that_are_no_pose_are_refused_by_the_decoder():
    assert _reason(read_pose, b"\x13\x37 junk", None, INPUT, LIMITS) == "unknown_format"


def test_a_cloud_of_a_known_format_within_the_limit_passes_the_screen():
    cloud = wire.encode_cloud_msgpack(np.zeros((2, 3), np.float32), None, 1_000, "odom")
    screen_cloud_bytes(cloud, "application/msgpack", LIMITS)


@pytest.mark.parametrize(("payload", "reason"), [(b"", "empty"), (b"\x13\x37 junk", "unknown_format"),
                                                 (b"\x00" * 5000, "too_large")])
def test_a_cloud_that_fails_the_screen_is_refused_with_the_reason(payload, reason):
    assert _reason(screen_cloud_bytes, payload, None, LIMITS) == reason
