"""Reliability under bad input: oversized clouds refused before allocation and counted by reason,
and a soak of malformed messages at 1,000 per second mixed with valid 10 Hz traffic.

The soak lasts ``SLOPEMAP_SOAK_S`` seconds (default 5; ``SLOPEMAP_SOAK_S=30`` for the full figure).
Each test prints one ``reliability: {...}`` line with its measured figures (``pytest -s``).
"""

from __future__ import annotations

import os
import threading
import time
import tracemalloc

import msgpack
import numpy as np
import pytest
import zenoh
from rosbags.typesys import Stores, get_typestore

import svc
from slopemap import wire
from slopemap.core.pose import Pose
from test_reliability_faults import (
    MS,
    NS,
    SLOPE_DEG,
    latest,
    ramp_error_deg,
    rejected,
    report,
    settled,
    status_matching,
)

pytestmark = pytest.mark.serial  # bounds time or rate: run with nothing beside it (Makefile, test)

SOAK_S = float(os.environ.get("SLOPEMAP_SOAK_S", "5"))
BAD_PER_S = 1000
TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)


def lying_msgpack_cloud(width: int, height: int = 1) -> bytes:
    """A GroundCloud whose header claims ``width * height`` points over 12 bytes of data."""
    msg = msgpack.unpackb(wire.encode_cloud_msgpack(np.zeros((1, 3), np.float32), None, 1, "odom"))
    msg.update(width=width, height=height, row_step=12 * width)
    return msgpack.packb(msg, use_bin_type=True)


def lying_cdr_cloud(width: int, height: int = 1) -> bytes:
    """A CDR sensor_msgs/PointCloud2 whose header claims ``width * height`` points over 12 bytes."""
    T = TYPESTORE.types
    fields = [T["sensor_msgs/msg/PointField"](name=n, offset=4 * i, datatype=7, count=1) for i, n in enumerate("xyz")]
    msg = T["sensor_msgs/msg/PointCloud2"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=0), frame_id="odom"),
        height=height, width=width, fields=fields, is_bigendian=False, point_step=12, row_step=12 * width,
        data=np.zeros(12, np.uint8), is_dense=True)
    return bytes(TYPESTORE.serialize_cdr(msg, "sensor_msgs/msg/PointCloud2"))


def bin32_claiming_4gb() -> bytes:
    """A GroundCloud cut inside its ``data``, whose bin32 length claims 4 GiB."""
    good = wire.encode_cloud_msgpack(np.zeros((4, 3), np.float32), None, 1, "odom")
    cut = good.index(b"\xc4\x30")  # bin8 of the 48 data bytes
    return good[:cut] + b"\xc6\xff\xff\xff\xff" + b"\x00" * 16


def test_oversized_inputs_are_refused_before_allocation():
    """In process: claims of 3e8 or 2^32 points, a 4 GiB bin length and a too long payload raise the
    right WireError while allocating almost nothing (tracemalloc sees numpy's buffers too)."""
    limits = wire.DecodeLimits(max_points=100_000, max_payload_bytes=2_000_000)
    cases = {
        "msgpack_width_3e8": (lying_msgpack_cloud(300_000_000), "too_many_points"),
        "msgpack_65536x65536": (lying_msgpack_cloud(65536, 65536), "too_many_points"),
        "cdr_width_3e8": (lying_cdr_cloud(300_000_000), "too_many_points"),
        "cdr_65536x65536": (lying_cdr_cloud(65536, 65536), "too_many_points"),
        "bin32_4gib": (bin32_claiming_4gb(), "truncated"),
        "payload_3mb": (b"\x81" + bytes(3_000_000), "too_large"),
    }
    peaks = {}
    for name, (payload, reason) in cases.items():
        with pytest.raises(wire.WireError):  # once unmeasured: rosbags compiles its readers on first use
            wire.decode_cloud(payload, limits=limits)
        tracemalloc.start()
        try:
            with pytest.raises(wire.WireError) as info:
                wire.decode_cloud(payload, limits=limits)
            _, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
        assert info.value.reason == reason, (name, info.value)
        peaks[name] = peak
        assert peak < 256 * 1024, f"{name}: {peak} bytes allocated before refusing"
    report("oversized_in_process", peak_alloc_kb={k: round(v / 1024, 1) for k, v in peaks.items()})


def test_service_refuses_oversized_clouds_and_says_why(service):
    """The service with max_points 100k and max_payload_bytes 2 MB: lying headers, a real 150k-point
    cloud and 3 MB payloads are counted by reason, last_error names the reason each time, memory
    does not move, and a valid cloud afterwards makes the right map."""
    proc, session = service("--set", "input.max_points=100000", "--set", "input.max_payload_bytes=2000000",
                            "--set", "publish.status_period_s=0.2")
    status = svc.Collector()
    sub = session.declare_subscriber(f"{NS}/slope_map/status", status)
    st0 = status_matching(status, lambda s: s.rss_bytes is not None)
    big = svc.ramp_cloud(half_m=19.4, step_m=0.1)  # 150k points, 1.8 MB: under the byte limit
    assert 100_000 < len(big) and len(wire.encode_cloud_msgpack(big, None, 1, "odom")) < 2_000_000
    sends = [
        ("cloud", lying_msgpack_cloud(300_000_000), "too_many_points"),
        ("cloud", lying_cdr_cloud(65536, 65536), "too_many_points"),
        ("cloud", wire.encode_cloud_msgpack(big, None, time.time_ns(), "odom"), "too_many_points"),
        ("cloud", b"\x81" + bytes(3_000_000), "too_large"),
        ("pose", b"\x81" + bytes(3_000_000), "too_large"),
        ("cloud", bin32_claiming_4gb(), "truncated"),
    ]
    seen = []
    for what, payload, reason in sends:
        key = f"{NS}/ground_cloud" if what == "cloud" else f"{NS}/pose"
        counter = f"{'clouds' if what == 'cloud' else 'poses'}_rejected_{reason}"
        before = (status.latest_status().counters.get(counter, 0))
        session.put(key, payload)
        st = status_matching(status, lambda s: s.counters.get(counter, 0) == before + 1)
        assert st.last_error and reason in st.last_error, (reason, st.last_error)
        seen.append((counter, st.last_error[:100]))
    # then valid data
    t = time.time_ns()
    for dt in (-50 * MS, 50 * MS):
        svc.put_pose(session, f"{NS}/pose", svc.pose_at(t + dt))
    time.sleep(0.05)
    svc.put_cloud(session, f"{NS}/ground_cloud", svc.ramp_cloud(slope_deg=SLOPE_DEG, step_m=0.2), t)
    st = status_matching(status, lambda s: s.counters["clouds_processed"] == 1)
    c = st.counters
    assert rejected(c) == {"too_many_points": 3, "too_large": 1, "truncated": 1}, c
    assert rejected(c, "poses_rejected_") == {"too_large": 1}, c
    gm, att = latest(session, "layers=slope")
    assert ramp_error_deg(gm) < 0.5 and att["stale"] is False
    growth = st.rss_bytes - st0.rss_bytes
    report("oversized_service", rejected=rejected(c), poses_rejected=rejected(c, "poses_rejected_"),
           rss_growth_mb=round(growth / 2**20, 1), last_errors=[e for _, e in seen])
    assert growth < 64 * 2**20, f"RSS grew {growth / 2**20:.0f} MB"
    assert proc.proc.poll() is None
    sub.undeclare()
    assert proc.stop() == 0


# ------------------------------------------------------------------------------------------------
# The soak


def _mutations(base: bytes, rng: np.random.Generator) -> bytes:
    data = bytearray(base)
    for _ in range(int(rng.integers(1, 4))):
        if not data:
            break
        i = int(rng.integers(0, len(data)))
        kind = int(rng.integers(0, 4))
        if kind == 0:
            data[i] ^= 1 << int(rng.integers(0, 8))
        elif kind == 1:
            del data[i:]
        elif kind == 2:
            data[i:i] = rng.bytes(int(rng.integers(1, 8)))
        else:
            data[i] = int(rng.choice([0x00, 0xFF, 0x7F, 0x80, 0xC1]))
    return bytes(data)


def malformed_pool(seed: int = 1, size: int = 400) -> tuple[list[bytes], list[bytes]]:
    """``(clouds, poses)``: payloads every one of which the decoders refuse with a WireError."""
    rng = np.random.default_rng(seed)
    xyz = rng.normal(size=(50, 3)).astype(np.float32)
    pose = Pose(1_700_000_000_000_000_000, (1.0, 2.0, 0.0), (0.0, 0.0, 0.0, 1.0))
    cloud_bases = [wire.encode_cloud_msgpack(xyz, None, pose.stamp_ns, "odom"),
                   wire.encode_cloud_cdr(xyz, None, pose.stamp_ns, "odom")]
    pose_bases = [wire.encode_pose_msgpack(pose, "odom"), wire.encode_pose_cdr(pose, "odom")]
    fixed_clouds = [b"", b"\xff\xfe", b"\x81\xa3abc\x01", lying_msgpack_cloud(300_000_000), lying_cdr_cloud(65536, 65536),
                    bin32_claiming_4gb(), msgpack.packb([1, 2, 3]), b"\x00\x01\x00\x00" + rng.bytes(64)]
    fixed_poses = [b"", wire.encode_pose_msgpack(Pose(1, (float("nan"), 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)), "odom"),
                   wire.encode_pose_msgpack(Pose(1, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0)), "odom"), b"\x00\x01"]

    def refused(decode, payload: bytes) -> bool:
        try:
            decode(payload, "zenoh/bytes")
        except wire.WireError:
            return True
        return False

    def fill(bases, fixed, decode):
        out = [p for p in fixed if refused(decode, p)]
        assert len(out) == len(fixed)
        for _ in range(20 * size):
            if len(out) >= size:
                break
            kind = rng.integers(0, 5)
            p = rng.bytes(int(rng.integers(1, 200))) if kind == 0 else _mutations(bases[int(rng.integers(len(bases)))], rng)
            if refused(decode, p):
                out.append(p)
        return out

    return fill(cloud_bases, fixed_clouds, wire.decode_cloud), fill(pose_bases, fixed_poses, wire.decode_pose)


def test_malformed_flood_with_valid_traffic(service):
    """1,000 malformed messages per second (800 clouds, 200 poses) for SLOPEMAP_SOAK_S s mixed with
    valid 10 Hz scans: the service stays up, every valid cloud is processed or counted as dropped by
    the latest-only rule, every malformed one is refused by reason, the ramp's slope stays right
    during and after, and resident memory stays bounded."""
    proc, session = service("--set", "publish.status_period_s=0.5")
    status = svc.Collector()
    sub = session.declare_subscriber(f"{NS}/slope_map/status", status)
    bad_clouds, bad_poses = malformed_pool()
    block = {"congestion_control": zenoh.CongestionControl.BLOCK}
    cloud_key, pose_key = f"{NS}/ground_cloud", f"{NS}/pose"
    xyz = svc.ramp_cloud(slope_deg=SLOPE_DEG, step_m=0.2)
    stop = threading.Event()
    sent = {"bad_clouds": 0, "bad_poses": 0, "clouds": 0, "poses": 0}
    errors: list[BaseException] = []

    def bad_loop() -> None:
        try:
            tick, start, i = 0.01, time.monotonic(), 0
            while not stop.is_set() and time.monotonic() - start < SOAK_S:
                for k in range(10):  # 10 per 10 ms tick: 8 clouds, 2 poses
                    if k < 8:
                        session.put(cloud_key, bad_clouds[i % len(bad_clouds)], **block)
                        sent["bad_clouds"] += 1
                    else:
                        session.put(pose_key, bad_poses[i % len(bad_poses)], **block)
                        sent["bad_poses"] += 1
                    i += 1
                n = sent["bad_clouds"] + sent["bad_poses"]
                delay = start + n / BAD_PER_S - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
        except BaseException as exc:  # noqa: BLE001
            errors.append(exc)

    def valid_loop() -> None:
        try:
            start, stamp = time.monotonic(), time.time_ns()
            while not stop.is_set() and time.monotonic() - start < SOAK_S:
                for dt in (-50 * MS, 50 * MS):
                    session.put(pose_key, wire.encode_pose_msgpack(svc.pose_at(stamp + dt), "odom"), **block)
                    sent["poses"] += 1
                time.sleep(0.003)  # a scan follows its poses; back to back, the cloud can overtake them
                session.put(cloud_key, wire.encode_cloud_msgpack(xyz, None, stamp, "odom"), **block)
                sent["clouds"] += 1
                stamp += 100 * MS
                delay = start + sent["clouds"] * 0.1 - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
        except BaseException as exc:  # noqa: BLE001
            errors.append(exc)

    time.sleep(0.5)
    t0 = time.monotonic()
    threads = [threading.Thread(target=f, daemon=True) for f in (bad_loop, valid_loop)]
    for th in threads:
        th.start()
    checks = []
    try:
        for _ in range(int(SOAK_S) + 5):  # bounded: about one query a second
            time.sleep(1.0)
            if not any(th.is_alive() for th in threads):
                break
            gm, att = latest(session, "layers=slope")
            if gm is not None:
                checks.append((ramp_error_deg(gm), att["stale"]))
    finally:
        stop.set()
        for th in threads:
            th.join(10)
    elapsed = time.monotonic() - t0
    assert not errors, errors
    n_bad = sent["bad_clouds"] + sent["bad_poses"]
    total_clouds = sent["clouds"] + sent["bad_clouds"]
    st = status_matching(status, lambda s: s.counters["clouds_received"] == total_clouds and settled(s)
                         and s.counters["poses_received"] == sent["poses"] + sent["bad_poses"], timeout=20)
    c = st.counters
    assert proc.proc.poll() is None
    refused_clouds = sum(rejected(c).values())
    refused_poses = sum(rejected(c, "poses_rejected_").values())
    # malformed clouds are refused by decode reasons only; no valid cloud is refused
    assert not {"no_pose", "unknown_frame", "internal_error"} & set(rejected(c)), c
    assert refused_poses == sent["bad_poses"], c
    # valid clouds: processed or dropped by the latest-only rule (a newer sample overwrote them)
    assert c["clouds_processed"] <= sent["clouds"] and refused_clouds <= sent["bad_clouds"]
    assert (sent["clouds"] - c["clouds_processed"]) + (sent["bad_clouds"] - refused_clouds) == c["clouds_dropped_overload"]
    assert c["clouds_processed"] >= 0.5 * sent["clouds"], (c, sent)
    # the map stays right during and after
    assert checks and all(err < 0.5 and not stale for err, stale in checks), checks
    gm, att = latest(session, "layers=slope")
    assert ramp_error_deg(gm) < 0.5
    # memory: after the first second, resident memory stays within 32 MB
    rss = [(t, wire.decode_status_msgpack(p).rss_bytes) for _, p, _, t in status.items()]
    t_first = rss[0][0]
    warm = [r for t, r in rss if t - t_first >= 1.5]
    growth = max(warm) - warm[0] if warm else 0
    report("malformed_flood", soak_s=round(elapsed, 1), bad_per_s=round(n_bad / min(elapsed, SOAK_S)),
           bad_sent=n_bad, valid_clouds=sent["clouds"], valid_processed=c["clouds_processed"],
           dropped_latest_only=c["clouds_dropped_overload"], refused_clouds=refused_clouds,
           refused_poses=refused_poses, reasons=rejected(c), max_slope_err_deg=round(max(e for e, _ in checks), 3),
           rss_mb_start=round(warm[0] / 2**20, 1) if warm else None, rss_mb_max=round(max(warm) / 2**20, 1),
           rss_growth_mb=round(growth / 2**20, 1))
    assert n_bad / min(elapsed, SOAK_S) > 0.5 * BAD_PER_S, "the sender could not keep the rate"
    assert growth < 32 * 2**20, f"RSS grew {growth / 2**20:.1f} MB"
    sub.undeclare()
    assert proc.stop() == 0
