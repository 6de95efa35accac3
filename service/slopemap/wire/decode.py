"""Decoding API of the inputs: format detection, :func:`decode_cloud`, :func:`decode_pose`.

Every malformed input raises :class:`WireError` and nothing else; its ``reason`` names a counter.
"""

from __future__ import annotations

import dataclasses
import math
import struct
from typing import Any

import msgpack
import numpy as np

from slopemap.core.pose import UNIT_QUATERNION_TOLERANCE, Pose
from slopemap.wire import cdr
from slopemap.wire import msgpack_codec
from slopemap.wire.errors import DEFAULT_LIMITS, DecodeLimits, WireError
from slopemap.wire.pointcloud import PointLayout, read_point_times, read_points

#: The two payload formats :func:`detect_format` tells apart.
FORMAT_MSGPACK = "msgpack"
FORMAT_CDR = "cdr"
#: The Zenoh encodings that name them (what publishers set; the ROS 2 bridge sets none).
ENCODING_MSGPACK = "application/msgpack"
ENCODING_CDR = "application/cdr"

#: Zenoh encoding -> format. Anything else (e.g. ``zenoh/bytes``, or none, as the ROS 2 bridge
#: sends) falls back to the first bytes.
_ENCODINGS = {
    ENCODING_MSGPACK: FORMAT_MSGPACK,
    "application/x-msgpack": FORMAT_MSGPACK,
    ENCODING_CDR: FORMAT_CDR,
}


@dataclasses.dataclass(frozen=True)
class Cloud:
    """A decoded ground cloud.

    Attributes:
        stamp_ns: stamp of the scan, ns.
        frame_id: frame of the points.
        xyz: ``(N, 3)`` float32 or float64 points, m; may be a read-only view on the payload.
        roughness: ``(N,)`` float roughness, or None when the cloud has no roughness field.
        time_s: float32 ``(N,)``, each point's time from ``stamp_ns``, s, when asked for and the
            cloud has a per-point time field (:data:`~slopemap.wire.pointcloud.TIME_FIELDS`); else None.
    """

    stamp_ns: int
    frame_id: str
    xyz: np.ndarray
    roughness: np.ndarray | None
    time_s: np.ndarray | None = None


def detect_format(payload: bytes | memoryview, encoding: str | None = None) -> str:
    """``"msgpack"`` or ``"cdr"``, from the Zenoh encoding when it names one, else the first bytes.

    A CDR payload starts with its encapsulation header, ``00 01 00 0p`` (little-endian) or
    ``00 00 00 0p`` (big-endian), p = 0..3 bytes of end padding; a msgpack message is a map, whose
    first byte is 0x80..0x8f, 0xde or 0xdf.
    """
    if encoding:
        base = str(encoding).split(";", 1)[0].strip().lower()
        if base in _ENCODINGS:
            return _ENCODINGS[base]
    if len(payload) == 0:
        raise WireError("empty", "payload is empty")
    head = bytes(payload[:4])
    if len(head) >= 4 and head[0] == 0 and head[1] in (0, 1) and head[2] == 0 and head[3] <= 3:
        return FORMAT_CDR
    if head[0] == 0 and len(head) < 4:
        raise WireError("truncated", f"{len(head)} bytes cannot hold a CDR header")
    if 0x80 <= head[0] <= 0x8F or head[0] in (0xDE, 0xDF):
        return FORMAT_MSGPACK
    raise WireError("unknown_format", f"payload starts with {head.hex(' ')}: neither a CDR header nor a msgpack map"
                    + (f" (encoding {encoding!r})" if encoding else ""))


def peek_stamp_ns(payload: bytes | memoryview, encoding: str | None = None) -> int | None:
    """The header stamp of a cloud without decoding its points, ns; None when it cannot be read
    (the full decode then says why). Cheap enough for a subscriber callback: a CDR header's
    stamp sits at a fixed offset; a msgpack message is read only up to its header, fed a first
    part of it (the whole only when the header comes after that)."""
    try:
        if detect_format(payload, encoding) == FORMAT_CDR:
            return cdr.cdr_stamp_ns(payload)
        for part in (memoryview(payload)[:_PEEK_BYTES], payload):
            unpacker = msgpack.Unpacker(raw=False, max_buffer_size=len(payload))
            unpacker.feed(part)
            try:
                return _msgpack_stamp_ns(unpacker)
            except msgpack.OutOfData:
                if len(part) == len(payload):
                    return None
        return None
    except (WireError, ValueError, TypeError, KeyError, struct.error, msgpack.UnpackException):
        return None


#: Bytes of a msgpack cloud fed to the stamp peek first: its header is one of its first keys.
_PEEK_BYTES = 4096


def _msgpack_stamp_ns(unpacker: msgpack.Unpacker) -> int | None:
    """The stamp of the ``header`` of the msgpack map ``unpacker`` reads, skipping other values."""
    for _ in range(unpacker.read_map_header()):
        if unpacker.unpack() == "header":
            stamp = unpacker.unpack()["stamp"]
            return int(stamp["sec"]) * 1_000_000_000 + int(stamp["nanosec"])
        unpacker.skip()
    return None


def decode_cloud(payload: bytes | memoryview, encoding: str | None = None, *,
                 limits: DecodeLimits = DEFAULT_LIMITS, roughness_field: str = "roughness",
                 point_times: bool = False) -> Cloud:
    """A GroundCloud (msgpack) or sensor_msgs/PointCloud2 (CDR) payload as a :class:`Cloud`;
    ``point_times``: read the per-point times too, when the cloud has them."""
    limits.check_payload(payload)
    if detect_format(payload, encoding) == FORMAT_CDR:
        msg = cdr.deserialize(payload, cdr.POINTCLOUD2)
        stamp_ns = cdr.stamp_of(msg.header, "PointCloud2")
    else:
        msg = msgpack_codec.decode_ground_cloud(payload, limits=limits)
        stamp_ns = msgpack_codec.stamp_ns_of(msg.header)
    layout = PointLayout.of(msg)
    xyz, roughness = read_points(layout, roughness_field=roughness_field, limits=limits)
    times = read_point_times(layout, stamp_ns) if point_times else None
    return Cloud(stamp_ns, msg.header.frame_id, xyz, roughness, None if times is None else times[1])


def _vehicle_pose(stamp_ns: int, body: Any, what: str) -> Pose:
    p, q = body.position, body.orientation
    position = (float(p.x), float(p.y), float(p.z))
    quat = (float(q.x), float(q.y), float(q.z), float(q.w))
    for name, v in zip(("position.x", "position.y", "position.z", "orientation.x", "orientation.y",
                        "orientation.z", "orientation.w"), position + quat):
        if not math.isfinite(v):
            raise WireError("non_finite", f"{what}.pose.{name} is {v}", field=f"pose.{name}")
    norm = math.sqrt(sum(c * c for c in quat))
    if abs(norm - 1.0) > UNIT_QUATERNION_TOLERANCE:
        what_q = "zero" if norm == 0.0 else f"not unit (|q| = {norm:.6g})"
        raise WireError("non_unit_quaternion", f"{what}.pose.orientation is {what_q}", field="pose.orientation")
    if abs(norm - 1.0) > 1e-9:  # leave rounding-level deviations alone: round trips stay bit-exact
        quat = tuple(c / norm for c in quat)  # type: ignore[assignment]
    return Pose(stamp_ns, position, quat)  # type: ignore[arg-type]


def decode_pose(payload: bytes | memoryview, encoding: str | None = None, *, ros_type: str = "auto",
                limits: DecodeLimits = DEFAULT_LIMITS) -> tuple[str, Pose]:
    """``(frame_id, Pose)`` of a Pose (msgpack), geometry_msgs/PoseStamped or nav_msgs/Odometry (CDR).

    ``ros_type`` (``"auto"``, ``"PoseStamped"``, ``"Odometry"``) applies to CDR payloads only.
    Non-finite values, quaternions off unit length by more than
    :data:`~slopemap.core.pose.UNIT_QUATERNION_TOLERANCE` (zero included) and stamps
    out of range are rejected; a quaternion within the tolerance is normalised.
    """
    if ros_type not in ("auto", "PoseStamped", "Odometry"):
        raise ValueError(f"ros_type must be 'auto', 'PoseStamped' or 'Odometry', got {ros_type!r}")
    limits.check_payload(payload)
    if detect_format(payload, encoding) == FORMAT_CDR:
        stamp_ns, frame_id, body = cdr.decode_pose_cdr(payload, ros_type)
        return frame_id, _vehicle_pose(stamp_ns, body, ros_type if ros_type != "auto" else "Pose")
    msg = msgpack_codec.decode_pose_message(payload, limits=limits)
    return msg.header.frame_id, _vehicle_pose(msgpack_codec.stamp_ns_of(msg.header), msg.pose, "Pose")
