"""A recorded drive into a running system: the bag's clouds and poses on the service's keys, in time.

Clouds and poses go out as the bag holds them, raw CDR with no encoding, exactly as
zenoh-bridge-ros2dds carries them; poses taken from /tf go out as msgpack Pose (or CDR
PoseStamped, ``tf_format="cdr"``).

At ``rate`` 0 the bag goes out as fast as the service takes it: the service keeps only the newest
cloud while it works on one, so each cloud waits for the service's Status to show it handled
before the next goes out.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh

from slopemap import wire
from slopemap.bag import cdr_stamp_ns, messages
from slopemap.client.status import StatusWatch
from slopemap.config import ServiceConfig
from slopemap.pipeline import CloudInput, PoseTrack
from slopemap.pipeline.decode import read_pose
from slopemap.recording.replay import BagClock, CloudHold, tf_transforms
from slopemap.recording.opened import OpenBag, bag_span

#: At ``rate`` 0, how long to wait for the service's Status to show a cloud handled, s, before
#: warning and going on (the service stopped, or publishes Status rarely).
HANDLED_TIMEOUT_S = 10.0


@dataclasses.dataclass(frozen=True)
class PublishOptions:
    """How a bag goes out.

    Attributes:
        rate: x real time; 0 paces to the service's Status.
        tf_format: ``"msgpack"`` or ``"cdr"``, the format of poses taken from /tf.
        wait_s: how long to wait for the service's subscribers before the first sample, s.
    """

    rate: float = 1.0
    tf_format: str = "msgpack"
    wait_s: float = 5.0


def publish(source: OpenBag, session: zenoh.Session, keys: dict[str, str], options: PublishOptions = PublishOptions(),
            *, stop: threading.Event | None = None, progress: Any = None,
            logger: logging.Logger | None = None) -> dict[str, int]:
    """Put the bag's clouds on their sources' keys (``source.routes``) and its poses on ``keys["pose"]``,
    at ``options.rate`` x real time.

    ``rate`` 0: as fast as the service takes them. After each cloud, wait (at most
    :data:`HANDLED_TIMEOUT_S`) until the service's Status on ``keys["status"]`` shows it handled;
    and hold each cloud back, as the offline replay does (:class:`CloudHold`), until the pose
    after it has gone out: no pose goes out while a cloud is waited on, so the service's own wait
    for it (in wall time) would run out.

    Returns the number of samples put per kind (``clouds``, ``poses``) and, at ``rate`` 0,
    ``unconfirmed``: clouds whose handling no Status showed in time.
    ``progress``, if given, is told ``update(bag_s, note)`` and ``finish(note)``.
    """
    log = logger or logging.getLogger("slopemap.replay")
    stop = stop or threading.Event()
    outbox = _Outbox(session, keys, source, options.tf_format, log)
    pacer = _StatusPacer(session, keys["status"], stop, log) if options.rate == 0 else None
    try:
        outbox.wait_for_subscribers(options.wait_s, stop)
        if pacer is not None:
            pacer.start()
        _Playback(source, outbox, pacer, stop).run(options.rate, progress)
        return outbox.counts if pacer is None else {**outbox.counts, "unconfirmed": pacer.unconfirmed}
    finally:
        if pacer is not None:
            pacer.close()
        outbox.close()


class _Outbox:
    """The bag's samples on the service's keys, counted per kind (:attr:`counts`).

    Clouds and poses go out as the bag holds them (raw CDR, no encoding, as the ROS 2 bridge
    carries them); poses taken from /tf as msgpack Pose, or CDR PoseStamped with ``tf_format="cdr"``.
    """

    def __init__(self, session: zenoh.Session, keys: dict[str, str], source: OpenBag, tf_format: str,
                 log: logging.Logger) -> None:
        opts = {"congestion_control": zenoh.CongestionControl.BLOCK}
        self._pose_key = keys["pose"]
        # One publisher per source key the bag's cloud topics go to (keys.cloud with no input.clouds).
        self._cloud_pubs = {r.key: session.declare_publisher(r.key, **opts) for r in source.routes.values()}
        self._cloud_key = ", ".join(self._cloud_pubs)
        self._pose_pub = session.declare_publisher(self._pose_key, **opts)
        self._source = source
        self._tf_format = tf_format
        self._log = log
        self._msgpack = zenoh.Encoding(wire.ENCODING_MSGPACK)
        self.counts = {"clouds": 0, "poses": 0}

    def wait_for_subscribers(self, wait_s: float, stop: threading.Event) -> None:
        """Wait up to ``wait_s`` for a subscriber on both keys; warn and go on without."""
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline and not stop.is_set():
            if all(p.matching_status.matching for p in self._cloud_pubs.values()) and \
                    self._pose_pub.matching_status.matching:
                return
            time.sleep(0.05)
        if not stop.is_set():
            self._log.warning("no subscriber on %s and %s after %.1f s; publishing anyway", self._cloud_key,
                              self._pose_key, wait_s)

    def put_cloud(self, raw: bytes, cloud_source: CloudInput) -> None:
        self._cloud_pubs[cloud_source.key].put(raw)  # as the ROS 2 bridge: raw CDR with its header, no encoding
        self.counts["clouds"] += 1

    def put_poses(self, conn: Any, raw: bytes) -> list[bytes]:
        """Put one pose message's poses (one, or a /tf message's for the vehicle); returns them as the
        service's pipeline takes them (the raw message, or msgpack Pose)."""
        poser = self._source.tf_poser
        if poser is None:
            self._pose_pub.put(raw)
            self.counts["poses"] += 1
            return [raw]
        out = []
        for pose in poser.poses(tf_transforms(raw, conn.topic)):
            msgpack_pose = wire.encode_pose_msgpack(pose, poser.parent)
            if self._tf_format == "cdr":
                self._pose_pub.put(wire.encode_pose_cdr(pose, poser.parent))
            else:
                self._pose_pub.put(msgpack_pose, encoding=self._msgpack)
            self.counts["poses"] += 1
            out.append(msgpack_pose)
        return out

    def close(self) -> None:
        for pub in self._cloud_pubs.values():
            pub.undeclare()
        self._pose_pub.undeclare()


class _StatusPacer:
    """At ``rate`` 0: after each cloud, wait until the service's Status shows it handled.

    The service keeps only the newest cloud while it works on one; waiting for each to be handled
    (processed, refused or dropped) is what lets the next one go out without overwriting it.
    :attr:`unconfirmed` counts the clouds no Status showed handled within :data:`HANDLED_TIMEOUT_S`.
    """

    def __init__(self, session: zenoh.Session, status_key: str, stop: threading.Event, log: logging.Logger) -> None:
        self._watch = StatusWatch()
        self._key = status_key
        self._stop = stop
        self._log = log
        self._sub = session.declare_subscriber(status_key, self._watch)
        self._target: int | None = None  # the handled count that shows the last cloud; None: no Status
        self.unconfirmed = 0

    def _alive(self) -> bool:
        return not self._stop.is_set()

    def start(self) -> None:
        """Wait for the first Status: the handled count to pace from."""
        first = self._watch.wait_first(HANDLED_TIMEOUT_S, self._alive)
        self._target = None if first is None else StatusWatch.handled(first)
        if self._target is None and not self._stop.is_set():
            self._log.warning("no Status on %s after %.0f s; publishing as fast as possible, so clouds may be "
                              "dropped", self._key, HANDLED_TIMEOUT_S)

    def after_cloud(self, number: int) -> None:
        """Wait until the Status shows one more cloud handled: the ``number``-th put (from 1)."""
        if self._target is None:  # no Status to pace to
            self.unconfirmed += 1
            return
        self._target += 1
        if self._watch.wait_handled(self._target, HANDLED_TIMEOUT_S, self._alive) is None and not self._stop.is_set():
            self.unconfirmed += 1
            self._log.warning("the service's Status did not show cloud %d handled within %.0f s; going on",
                              number, HANDLED_TIMEOUT_S)
            latest = self._watch.latest
            self._target = StatusWatch.handled(latest) if latest is not None else self._target

    def close(self) -> None:
        self._sub.undeclare()


class _PoseHold:
    """At ``rate`` 0: each cloud held back, in bag time, as long as the service would wait for the
    pose after it (:class:`CloudHold`), judged from the poses put so far.

    The poses go into a pose track of its own; a pose it refuses is the service's to count and
    tell, so here it is dropped without a word.
    """

    def __init__(self, cfg: ServiceConfig, release: Callable[[bytes, CloudInput], None]) -> None:
        self._clock = BagClock()
        self._poses = PoseTrack.of(cfg, self._clock)
        self._input = cfg.input
        self._limits = wire.DecodeLimits(max_points=cfg.input.max_points,
                                         max_payload_bytes=cfg.input.max_payload_bytes)
        self._hold = CloudHold(self._poses, release)

    def flush(self, now_ns: int | None) -> None:
        """Release the clouds the service would have taken by bag time ``now_ns`` (None: all)."""
        if now_ns is not None:
            self._clock.now = now_ns
        self._hold.flush(now_ns)

    def cloud(self, log_ns: int, raw: bytes, source: CloudInput) -> None:
        self._hold.add(log_ns, cdr_stamp_ns(raw), raw, source)

    def pose(self, payload: bytes) -> None:
        try:
            self._poses.add(read_pose(payload, None, self._input, self._limits))
        except wire.WireError:
            pass


class _Unheld:
    """At a ``rate`` above 0: each cloud goes out as it is read; the service's own wait places it."""

    def __init__(self, release: Callable[[bytes, CloudInput], None]) -> None:
        self._release = release

    def flush(self, now_ns: int | None) -> None:
        pass

    def cloud(self, log_ns: int, raw: bytes, source: CloudInput) -> None:
        self._release(raw, source)

    def pose(self, payload: bytes) -> None:
        pass


class _Playback:
    """The bag read once in log-time order: each message out at its time (``rate`` > 0) or as fast as
    the service takes it (``rate`` 0, with a :class:`_StatusPacer`)."""

    def __init__(self, source: OpenBag, outbox: _Outbox, pacer: _StatusPacer | None, stop: threading.Event) -> None:
        self._source = source
        self._outbox = outbox
        self._pacer = pacer
        self._stop = stop

    def run(self, rate: float, progress: Any) -> None:
        source, stop, counts = self._source, self._stop, self._outbox.counts
        sel = source.selection
        cloud_of = {c.id: source.routes[c.topic] for c in sel.cloud}
        start_ns, _ = bag_span(source.reader)
        clouds: _PoseHold | _Unheld = _PoseHold(source.cfg, self._put_cloud) if rate == 0 else _Unheld(self._put_cloud)
        wall0_s = time.monotonic()
        for conn, log_ns, raw in messages(source.reader, list(sel.cloud) + list(sel.pose)):
            if stop.is_set():
                break
            bag_s = (log_ns - start_ns) / 1e9
            if rate > 0 and not _sleep_until(wall0_s + bag_s / rate, stop):
                break
            clouds.flush(log_ns)  # the clouds whose wait ran out before this message
            if conn.id in cloud_of:
                clouds.cloud(log_ns, raw, cloud_of[conn.id])
            else:
                for pose in self._outbox.put_poses(conn, raw):
                    clouds.pose(pose)
            clouds.flush(log_ns)
            if progress is not None:
                progress.update(bag_s, f"{counts['clouds']} clouds")
        if not stop.is_set():
            clouds.flush(None)
        if progress is not None:
            progress.finish(f"{counts['clouds']} clouds" + (" (interrupted)" if stop.is_set() else ""))

    def _put_cloud(self, raw: bytes, cloud_source: CloudInput) -> None:
        self._outbox.put_cloud(raw, cloud_source)
        if self._pacer is not None:
            self._pacer.after_cloud(self._outbox.counts["clouds"])


def _sleep_until(monotonic_s: float, stop: threading.Event) -> bool:
    """Wait until ``time.monotonic()`` reaches ``monotonic_s``; False if stopped meanwhile."""
    delay_s = monotonic_s - time.monotonic()
    return not (delay_s > 0 and stop.wait(delay_s))


def frame_advice(source: OpenBag) -> list[str]:
    """What a service that refused the bag's clouds as ``unknown_frame`` must be configured with to
    place them (lines; empty when the first cloud does not decode): the sensor's extrinsic from the
    bag's /tf_static as a TOML block when the clouds are in a sensor frame, and the frames."""
    first = next(iter(messages(source.reader, list(source.selection.cloud))), None)
    if first is None:
        return []
    try:
        frame = wire.decode_cloud(first[2]).frame_id
    except wire.WireError:
        return []
    inp = source.cfg.input
    lines = []
    if frame in source.extrinsics:
        e = source.extrinsics[frame]
        lines += [f"clouds are in the sensor frame {frame!r}; give the service its extrinsic, from the bag's "
                  f"/tf_static:", f"  [input.extrinsics.{frame}]",
                  f"  translation = [{', '.join(f'{v:.9g}' for v in e.position)}]",
                  f"  rotation = [{', '.join(f'{v:.9g}' for v in e.orientation)}]"]
    lines.append(f"the bag's poses are {inp.map_frame!r} -> {inp.vehicle_frame!r}: the service needs "
                 f"input.map_frame = {inp.map_frame!r} and input.vehicle_frame = {inp.vehicle_frame!r} "
                 f"(clouds in {frame!r})")
    return lines
