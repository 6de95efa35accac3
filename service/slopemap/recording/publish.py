"""A recorded drive into a running system: the bag's clouds and poses on the service's keys, in time.

Clouds and poses go out as the bag holds them, raw CDR with no encoding, exactly as
zenoh-bridge-ros2dds carries them; poses taken from /tf go out as msgpack Pose (or CDR
PoseStamped, ``tf_format="cdr"``).

At ``rate`` 0 the bag goes out as fast as the service takes it: the service keeps only the newest
cloud while it works on one, so each cloud waits for the service's Status to show it handled
before the next goes out.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

import zenoh

from slopemap import wire
from slopemap.bag import cdr_stamp_ns, messages
from slopemap.client.status import StatusWatch
from slopemap.pipeline import Counters, Pipeline, UpdateTimes
from slopemap.recording.replay import BagClock, CloudHold, tf_transforms
from slopemap.recording.opened import OpenBag, bag_span

#: At ``rate`` 0, how long to wait for the service's Status to show a cloud handled, s, before
#: warning and going on (the service stopped, or publishes Status rarely).
HANDLED_TIMEOUT_S = 10.0


def publish(source: OpenBag, session: zenoh.Session, keys: dict[str, str], *, rate: float = 1.0,
            tf_format: str = "msgpack", wait_s: float = 5.0, stop: threading.Event | None = None,
            progress: Any = None, logger: logging.Logger | None = None) -> dict[str, int]:
    """Put the bag's clouds and poses on ``keys["cloud"]`` / ``keys["pose"]`` at ``rate`` x real time.

    ``rate`` 0: as fast as the service takes them. After each cloud, wait (at most
    :data:`HANDLED_TIMEOUT_S`) until the service's Status on ``keys["status"]`` shows it handled;
    and hold each cloud back, as the offline replay does (:class:`CloudHold`), until the pose
    after it has gone out, since no pose goes out while a cloud is waited on.

    Returns the number of samples put per kind (``clouds``, ``poses``) and, at ``rate`` 0,
    ``unconfirmed``: clouds whose handling no Status showed in time.
    ``progress``, if given, is told ``update(bag_s, note)`` and ``finish(note)``.
    """
    log = logger or logging.getLogger("slopemap.replay")
    stop = stop or threading.Event()
    opts = {"congestion_control": zenoh.CongestionControl.BLOCK}
    cloud_pub = session.declare_publisher(keys["cloud"], **opts)
    pose_pub = session.declare_publisher(keys["pose"], **opts)
    watch = StatusWatch() if rate == 0 else None
    alive = lambda: not stop.is_set()  # noqa: E731
    status_sub = session.declare_subscriber(keys["status"], watch) if watch is not None else None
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
        pace: dict[str, int | None] = {"target": None}  # the handled count that shows the last cloud
        if watch is not None:
            counts["unconfirmed"] = 0
            first = watch.wait_first(HANDLED_TIMEOUT_S, alive)
            pace["target"] = None if first is None else StatusWatch.handled(first)
            if pace["target"] is None and not stop.is_set():
                log.warning("no Status on %s after %.0f s; publishing as fast as possible, so clouds may be "
                            "dropped", keys["status"], HANDLED_TIMEOUT_S)

        def put_cloud(raw: bytes) -> None:
            nonlocal first_cloud
            if first_cloud:
                first_cloud = False
                _note_cloud_frame(raw, source, log)
            cloud_pub.put(raw)  # as the ROS 2 bridge: raw CDR with its header, no encoding
            counts["clouds"] += 1
            if watch is None:
                return
            if pace["target"] is None:  # no Status to pace to
                counts["unconfirmed"] += 1
                return
            pace["target"] += 1
            if watch.wait_handled(pace["target"], HANDLED_TIMEOUT_S, alive) is None and not stop.is_set():
                counts["unconfirmed"] += 1
                log.warning("the service's Status did not show cloud %d handled within %.0f s; going on",
                            counts["clouds"], HANDLED_TIMEOUT_S)
                pace["target"] = StatusWatch.handled(watch.latest) if watch.latest is not None else pace["target"]

        def put_poses(conn: Any, raw: bytes) -> list[bytes]:
            """Put one pose message's poses; returns them as the pipeline takes them."""
            if source.tf_poser is None:
                pose_pub.put(raw)
                counts["poses"] += 1
                return [raw]
            out = []
            for pose in source.tf_poser.poses(tf_transforms(raw, conn.topic)):
                msgpack_pose = wire.encode_pose_msgpack(pose, source.tf_poser.parent)
                if tf_format == "cdr":
                    pose_pub.put(wire.encode_pose_cdr(pose, source.tf_poser.parent))
                else:
                    pose_pub.put(msgpack_pose, encoding=msgpack_enc)
                counts["poses"] += 1
                out.append(msgpack_pose)
            return out

        # At rate 0, the poses put so far, in a pipeline of their own, decide how long each cloud is
        # held: as long as the service would wait for the pose after it, in bag time. Its warnings
        # (a pose refused, a reset) are the service's to give, so it logs nowhere.
        clock = BagClock()
        shadow = Pipeline(source.cfg, Counters(), UpdateTimes(), _silent_logger(), wall_ns=clock,
                          block_for_poses=False) if rate == 0 else None
        hold = CloudHold(shadow, clock, put_cloud) if shadow is not None else None
        for conn, log_ns, raw in messages(source.reader, list(sel.cloud) + list(sel.pose)):
            if stop.is_set():
                break
            bag_s = (log_ns - start_ns) / 1e9
            if rate > 0:
                delay = wall0 + bag_s / rate - time.monotonic()
                if delay > 0 and stop.wait(delay):
                    break
            clock.now = log_ns
            if hold is not None:
                hold.flush(log_ns)
            if conn.id in cloud_ids:
                if hold is None:
                    put_cloud(raw)
                else:
                    hold.add(log_ns, cdr_stamp_ns(raw), raw)
            else:
                for pose in put_poses(conn, raw):
                    if shadow is not None:
                        shadow.on_pose(pose)
            if hold is not None:
                hold.flush(log_ns)
            if progress is not None:
                progress.update(bag_s, f"{counts['clouds']} clouds")
        if hold is not None and not stop.is_set():
            hold.flush(None)
        if progress is not None:
            progress.finish(f"{counts['clouds']} clouds" + (" (interrupted)" if stop.is_set() else ""))
        return counts
    finally:
        if status_sub is not None:
            status_sub.undeclare()
        cloud_pub.undeclare()
        pose_pub.undeclare()


def _silent_logger() -> logging.Logger:
    log = logging.getLogger("slopemap.replay.pose-hold")
    log.propagate = False
    if not log.handlers:
        log.addHandler(logging.NullHandler())
    return log


def _note_cloud_frame(raw: bytes, source: OpenBag, log: logging.Logger) -> None:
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
