"""Fuzz target over the decoders and the service's data path: many examples, outside the default run.

Run with::

    SLOPEMAP_FUZZ_EXAMPLES=20000 .venv/bin/python -m pytest tests/fuzz -p no:cacheprovider

Without ``SLOPEMAP_FUZZ_EXAMPLES`` every test here is skipped. It builds on
``tests/property/test_wire_fuzz.py`` (its valid messages, mutations and "only WireError escapes"
check, run here with far more examples) and adds what that file does not look at: point-cloud
headers with extreme sizes and steps in both codecs, the size and memory of whatever does decode,
and the service's :class:`Pipeline`, which must count every input under a reason and never fail
internally.
"""

from __future__ import annotations

import logging
import os
import sys
import tracemalloc
from pathlib import Path

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rosbags.typesys import Stores, get_typestore

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "property"))
from test_wire_fuzz import VALID, decode_all, msgpack_values, mutated  # noqa: E402

from slopemap.config import load  # noqa: E402
from slopemap import wire  # noqa: E402
from slopemap.pipeline import Counters, Pipeline, UpdateTimes  # noqa: E402

EXAMPLES = int(os.environ.get("SLOPEMAP_FUZZ_EXAMPLES", "0"))
pytestmark = pytest.mark.skipif(EXAMPLES <= 0, reason="fuzz target: set SLOPEMAP_FUZZ_EXAMPLES=N to run")

FUZZ = settings(max_examples=max(EXAMPLES, 1), deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.filter_too_much])
LIMITS = wire.DecodeLimits(max_points=4096, max_payload_bytes=1 << 20)
TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)
ENCODINGS = st.sampled_from([None, "application/msgpack", "application/cdr", "zenoh/bytes"])

#: sizes that break naive arithmetic: zero, one, int32 and uint32 edges, products past 2^32 and 2^64
EXTREME = st.sampled_from([0, 1, 2, 3, 4, 7, 12, 16, 4095, 4096, 4097, 2**16, 2**31 - 1, 2**31, 2**32 - 1])
SIZES = st.one_of(EXTREME, st.integers(0, 64))


def check_cloud(cloud: wire.Cloud, payload_len: int) -> None:
    """What a decoded cloud may be: at most max_points points, shaped (N, 3), floats."""
    assert cloud.xyz.ndim == 2 and cloud.xyz.shape[1] == 3
    assert len(cloud.xyz) <= LIMITS.max_points
    assert cloud.xyz.dtype in (np.float32, np.float64)
    assert cloud.xyz.nbytes <= 3 * 8 * max(payload_len, 1)  # never more points than the payload holds
    if cloud.roughness is not None:
        assert cloud.roughness.shape == (len(cloud.xyz),)


def decode_bounded(payload: bytes, encoding: str | None = None) -> None:
    """decode_cloud under LIMITS: a WireError with a counter-safe reason, or a bounded cloud,
    allocating no more than a few times the payload."""
    tracemalloc.start()
    try:
        try:
            cloud = wire.decode_cloud(payload, encoding, limits=LIMITS)
        except wire.WireError as exc:
            assert exc.reason and exc.reason.replace("_", "").isalnum() and exc.reason == exc.reason.lower()
            cloud = None
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    if cloud is not None:
        check_cloud(cloud, len(payload))
    assert peak <= 4 * len(payload) + 512 * 1024, f"{peak} bytes for a {len(payload)}-byte payload"


# ------------------------------------------------------------------------------------------------
# The property file's checks, with many more examples


@FUZZ
@given(st.binary(max_size=4096), ENCODINGS)
def test_fuzz_random_bytes(payload, encoding):
    decode_all(payload, encoding)


@FUZZ
@given(mutated())
def test_fuzz_mutated_valid_messages(payload):
    decode_all(payload)
    decode_bounded(payload)


@FUZZ
@given(st.data())
def test_fuzz_structurally_mutated_msgpack(data):
    base = msgpack.unpackb(data.draw(st.sampled_from([VALID[0], VALID[3]])), raw=False)
    for _ in range(data.draw(st.integers(1, 3))):
        node = base
        keys = data.draw(st.lists(st.sampled_from(["header", "stamp", "pose", "position", "orientation",
                                                   "fields", 0, 1, 2, 3]), max_size=3))
        for key in keys:
            child = node.get(key) if isinstance(node, dict) else (
                node[key] if isinstance(key, int) and isinstance(node, list) and key < len(node) else None)
            if not isinstance(child, (dict, list)):
                break
            node = child
        if isinstance(node, dict) and node:
            k = data.draw(st.sampled_from(sorted(node, key=str)))
            node[k] = data.draw(msgpack_values)
    decode_all(msgpack.packb(base, use_bin_type=True))


# ------------------------------------------------------------------------------------------------
# Point-cloud headers with extreme sizes (new here)


@st.composite
def cloud_layouts(draw):
    """``(height, width, point_step, row_step, fields, data_len, is_bigendian)`` of a hostile header."""
    height, width = draw(SIZES), draw(SIZES)
    point_step = draw(st.one_of(EXTREME, st.integers(0, 40)))
    row_step = draw(st.one_of(EXTREME, st.just(min(width * point_step, 2**32 - 1)), st.integers(0, 512)))
    names = draw(st.lists(st.sampled_from(["x", "y", "z", "roughness", "i"]), min_size=0, max_size=6))
    fields = [{"name": n, "offset": draw(st.one_of(st.integers(0, 40), EXTREME)),
               "datatype": draw(st.integers(1, 8)), "count": draw(st.sampled_from([0, 1, 1, 1, 2, 2**32 - 1]))}
              for n in names]
    natural = height * row_step
    data_len = draw(st.one_of(st.just(natural if natural <= 65536 else 0), st.integers(0, 4096)))
    return height, width, point_step, row_step, fields, data_len, draw(st.booleans())


@FUZZ
@given(cloud_layouts(), st.binary(min_size=64, max_size=64))
def test_fuzz_msgpack_cloud_headers(layout, noise):
    height, width, point_step, row_step, fields, data_len, big = layout
    data = (noise * (data_len // 64 + 1))[:data_len]
    payload = msgpack.packb({
        "schema": "slopemap.GroundCloud/1", "header": {"stamp": {"sec": 1, "nanosec": 2}, "frame_id": "odom"},
        "height": height, "width": width, "fields": fields, "is_bigendian": big, "point_step": point_step,
        "row_step": row_step, "data": data, "is_dense": False}, use_bin_type=True)
    decode_bounded(payload)


@FUZZ
@given(cloud_layouts(), st.binary(min_size=64, max_size=64), st.booleans())
def test_fuzz_cdr_cloud_headers(layout, noise, little_endian):
    height, width, point_step, row_step, fields, data_len, big = layout
    T = TYPESTORE.types
    data = np.frombuffer((noise * (data_len // 64 + 1))[:data_len], np.uint8)
    msg = T["sensor_msgs/msg/PointCloud2"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=2), frame_id="odom"),
        height=height, width=width,
        fields=[T["sensor_msgs/msg/PointField"](name=f["name"], offset=f["offset"], datatype=f["datatype"],
                                                 count=f["count"]) for f in fields],
        is_bigendian=big, point_step=point_step, row_step=row_step, data=data, is_dense=False)
    payload = bytes(TYPESTORE.serialize_cdr(msg, "sensor_msgs/msg/PointCloud2", little_endian=little_endian))
    decode_bounded(payload)
    # and the same bytes cut short, or with the data length field lying
    decode_bounded(payload[: max(4, len(payload) // 2)])


# ------------------------------------------------------------------------------------------------
# The service's data path


_PIPELINE: list[tuple[Pipeline, Counters]] = []


def pipeline() -> tuple[Pipeline, Counters]:
    if not _PIPELINE:
        cfg = load(environ={}, flags={"input.max_points": LIMITS.max_points,
                                        "input.max_payload_bytes": LIMITS.max_payload_bytes,
                                        "log.rate_limit_s": 3600}).config
        counters = Counters()
        logger = logging.getLogger("slopemap.fuzz")
        logger.addHandler(logging.NullHandler())
        logger.propagate = False
        _PIPELINE.append((Pipeline(cfg, counters, UpdateTimes(), logger), counters))
    return _PIPELINE[0]


@FUZZ
@given(st.one_of(mutated(), st.binary(max_size=512)), ENCODINGS, st.booleans())
def test_fuzz_pipeline_counts_every_input_under_a_reason(payload, encoding, as_pose):
    """The worker's and the pose callback's entry points never raise, never fail internally, and
    count every input they refuse under ``*_rejected_<reason>``."""
    p, counters = pipeline()
    prefix = "poses_rejected_" if as_pose else "clouds_rejected_"
    before = sum(v for k, v in counters.snapshot().items() if k.startswith(prefix))
    if as_pose:
        accepted = p.on_pose(payload, encoding)
    else:
        accepted = p.process_cloud(payload, encoding) is not None
    after = counters.snapshot()
    assert after.get("clouds_rejected_internal_error", 0) == 0, p.last_error
    refused = sum(v for k, v in after.items() if k.startswith(prefix)) - before
    assert refused == (0 if accepted else 1)
    if not accepted:
        assert p.last_error
