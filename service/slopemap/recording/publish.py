"""A recorded drive into a running system: the bag's clouds and poses on the service's keys, in time.

Clouds and poses go out as the bag holds them, raw CDR with no encoding, exactly as
zenoh-bridge-ros2dds carries them; poses taken from /tf go out as msgpack Pose (or CDR
PoseStamped, ``tf_format="cdr"``).
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

import zenoh

from slopemap import wire
from slopemap.bag import messages
from slopemap.recording.replay import tf_transforms
from slopemap.recording.source import Source, bag_span


def publish(source: Source, session: zenoh.Session, keys: dict[str, str], *, rate: float = 1.0,
            tf_format: str = "msgpack", wait_s: float = 5.0, stop: threading.Event | None = None,
            progress: Any = None, logger: logging.Logger | None = None) -> dict[str, int]:
    """Put the bag's clouds and poses on ``keys["cloud"]`` / ``keys["pose"]`` at ``rate`` x real time
    (``rate`` 0: as fast as possible). Returns the number of samples put per kind.

    ``progress``, if given, is told ``update(bag_s, note)`` and ``finish(note)``.
    """
    log = logger or logging.getLogger("slopemap.replay")
    stop = stop or threading.Event()
    opts = {"congestion_control": zenoh.CongestionControl.BLOCK}
    cloud_pub = session.declare_publisher(keys["cloud"], **opts)
    pose_pub = session.declare_publisher(keys["pose"], **opts)
    try:
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline and not stop.is_set():
            if cloud_pub.matching_status.matching and pose_pub.matching_status.matching:
                break
            time.sleep(0.05)
        else:
            if not stop.is_set():
                log.warning("no subscriber on %s and %s after %.1f s; publishing anyway", keys["cloud"],
                            keys["pose"], wait_s)
        sel = source.selection
        cloud_ids = {c.id for c in sel.cloud}
        start_ns, _ = bag_span(source.reader)
        counts = {"clouds": 0, "poses": 0}
        wall0 = time.monotonic()
        msgpack_enc = zenoh.Encoding(wire.ENCODING_MSGPACK)
        first_cloud = True
        for conn, log_ns, raw in messages(source.reader, list(sel.cloud) + list(sel.pose)):
            if stop.is_set():
                break
            bag_s = (log_ns - start_ns) / 1e9
            if rate > 0:
                delay = wall0 + bag_s / rate - time.monotonic()
                if delay > 0 and stop.wait(delay):
                    break
            if conn.id in cloud_ids:
                if first_cloud:
                    first_cloud = False
                    _note_cloud_frame(raw, source, log)
                cloud_pub.put(raw)  # as the ROS 2 bridge: raw CDR with its header, no encoding
                counts["clouds"] += 1
            elif source.tf_poser is not None:
                for pose in source.tf_poser.poses(tf_transforms(raw, conn.topic)):
                    if tf_format == "cdr":
                        pose_pub.put(wire.encode_pose_cdr(pose, source.tf_poser.parent))
                    else:
                        pose_pub.put(wire.encode_pose_msgpack(pose, source.tf_poser.parent), encoding=msgpack_enc)
                    counts["poses"] += 1
            else:
                pose_pub.put(raw)
                counts["poses"] += 1
            if progress is not None:
                progress.update(bag_s, f"{counts['clouds']} clouds")
        if progress is not None:
            progress.finish(f"{counts['clouds']} clouds" + (" (interrupted)" if stop.is_set() else ""))
        return counts
    finally:
        cloud_pub.undeclare()
        pose_pub.undeclare()


def _note_cloud_frame(raw: bytes, source: Source, log: logging.Logger) -> None:
    """Say what the running service must be configured with to place these clouds."""
    try:
        frame = wire.decode_cloud(raw).frame_id
    except wire.WireError as exc:
        log.warning("the first cloud does not decode: %s", exc)
        return
    inp = source.cfg.input
    if frame in source.extrinsics:
        e = source.extrinsics[frame]
        log.warning("clouds are in the sensor frame %r; the service needs its extrinsic from /tf_static:\n"
                    "  [input.extrinsics.%s]\n  translation = [%s]\n  rotation = [%s]", frame, frame,
                    ", ".join(f"{v:.9g}" for v in e.position), ", ".join(f"{v:.9g}" for v in e.orientation))
    log.info("the service must use map_frame %r and vehicle_frame %r (clouds in %r)", inp.map_frame,
             inp.vehicle_frame, frame)
