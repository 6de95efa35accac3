"""Recording the live input keys of a running system into a rosbag2 bag (``slopemap record``).

Subscribes to the cloud and pose keys (and with ``--outputs`` the CDR costmap and grid_map) and
writes every sample to ``OUT`` (mcap or sqlite3 storage) on the topic the ROS 2 bridge would use
(key ``a/b`` -> topic ``/a/b``), logged at its arrival time. CDR samples are written as they came;
msgpack GroundCloud and Pose are converted to sensor_msgs/PointCloud2 and geometry_msgs/PoseStamped.
A pose topic takes the type of its first sample (PoseStamped or Odometry); later poses of the
other type are converted to it. ``slopemap replay OUT`` reads the result.

Callbacks only enqueue; one thread decodes and writes, and :meth:`Recorder.stop` closes the bag
properly.
"""

from __future__ import annotations

import dataclasses
import logging
import queue
import threading
import time
from typing import Any

from slopemap import wire
from slopemap.bag import (ODOMETRY, POINTCLOUD2, POSE_STAMPED, TF_MESSAGE, TF_STATIC_TOPIC, BagError, BagWriter,
                          deserialize, tf_message_cdr)
from slopemap.config import ServiceConfig
from slopemap.core.pose import Pose
from slopemap.pipeline import RateLimiter
from slopemap.wire import cdr


@dataclasses.dataclass(frozen=True)
class _Item:
    kind: str  # cloud | pose | costmap | grid_map
    payload: bytes
    encoding: str | None
    log_ns: int


def topic_of(key: str) -> str:
    """The ROS 2 topic zenoh-bridge-ros2dds maps to ``key``."""
    return "/" + key.strip("/")


class Recorder:
    """Subscriptions on ``session`` and a writer thread into a :class:`slopemap.bag.BagWriter`.

    The bag is created, written and closed by the writer thread (sqlite3 storage allows one thread).

    Args:
        session: an open Zenoh session.
        cfg: the service configuration (keys, input options).
        out: the bag folder to create.
        storage: ``"mcap"`` or ``"sqlite3"``.
        outputs: also record the CDR costmap and grid_map.
    """

    def __init__(self, session: Any, cfg: ServiceConfig, out: Any, storage: str = "mcap", *, outputs: bool = False,
                 logger: logging.Logger | None = None, max_queue: int = 10_000) -> None:
        self.session = session
        self.cfg = cfg
        self.out = out
        self.storage = storage
        self.bag: Any = None
        self._ready = threading.Event()
        self.log = logger or logging.getLogger("slopemap.record")
        self.limited = RateLimiter(self.log, cfg.log.rate_limit_s)
        keys = cfg.keys.resolved()
        self.keys = {"cloud": keys["cloud"], "pose": keys["pose"]}
        if outputs:
            self.keys.update(costmap=keys["costmap"], grid_map=keys["grid_map"])
        self.topics = {kind: topic_of(key) for kind, key in self.keys.items()}
        self.limits = wire.DecodeLimits(max_points=cfg.input.max_points, max_payload_bytes=cfg.input.max_payload_bytes)
        self._queue: queue.Queue[_Item | None] = queue.Queue(maxsize=max_queue)
        self._subs: list[Any] = []
        self._thread: threading.Thread | None = None
        self.written = dict.fromkeys(self.keys, 0)
        self.written_static = 0  # sensor extrinsics written to /tf_static
        self.skipped: dict[str, int] = {}
        self.dropped = 0
        self.error: BaseException | None = None

    # ------------------------------------------------------------------ callbacks

    def _callback(self, kind: str) -> Any:
        def on_sample(sample: Any) -> None:
            encoding = str(sample.encoding) if sample.encoding is not None else None
            item = _Item(kind, sample.payload.to_bytes(), encoding, time.time_ns())
            try:
                self._queue.put_nowait(item)
            except queue.Full:
                self.dropped += 1
        return on_sample

    # ------------------------------------------------------------------ lifecycle

    def start(self) -> None:
        """Create the bag (:class:`BagError` if it cannot be), then subscribe."""
        self._thread = threading.Thread(target=self._write_loop, name="slopemap-record", daemon=True)
        self._thread.start()
        self._ready.wait()
        if self.bag is None:
            self._thread.join()
            self._thread = None
            raise self.error if isinstance(self.error, BagError) else BagError(str(self.error))
        for kind, key in self.keys.items():
            self._subs.append(self.session.declare_subscriber(key, self._callback(kind)))

    def stop(self) -> None:
        """Undeclare, write what is queued, close the bag."""
        for sub in self._subs:
            try:
                sub.undeclare()
            except Exception:
                pass
        self._subs.clear()
        if self._thread is not None:
            self._queue.put(None)
            self._thread.join()
            self._thread = None

    def _write_loop(self) -> None:
        try:
            self.bag = BagWriter(self.out, self.storage)
            self._write_extrinsics()
        except BagError as exc:
            self.error = exc
            return
        finally:
            self._ready.set()
        try:
            self._drain()
        finally:
            self.bag.close()

    def _drain(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            try:
                self.write(item)
            except BagError as exc:
                self.skipped[item.kind] = self.skipped.get(item.kind, 0) + 1
                self.limited.warning(f"record_{item.kind}", "%s sample skipped: %s", item.kind, exc)
            except Exception as exc:  # the bag cannot be written (disk full, ...): stop recording
                self.error = exc
                self.log.error("writing the bag failed: %s: %s", type(exc).__name__, exc)
                return

    def _write_extrinsics(self) -> None:
        """The configured sensor extrinsics on /tf_static, once, so that the bag replays on its own
        (a cloud in a sensor frame is placed with them)."""
        inputs = self.cfg.input
        static = dict(inputs.extrinsics)
        static.update({s.frame: s.extrinsic for s in inputs.clouds if s.frame is not None and s.extrinsic is not None})
        if not static:
            return
        now_ns = time.time_ns()
        transforms = [(inputs.vehicle_frame, frame, Pose(now_ns, tuple(e.translation), tuple(e.rotation)))
                      for frame, e in sorted(static.items())]
        self.bag.write(TF_STATIC_TOPIC, TF_MESSAGE, now_ns, tf_message_cdr(transforms))
        self.written_static = len(transforms)

    # ------------------------------------------------------------------ conversion

    def write(self, item: _Item) -> None:
        msgtype, raw = self.convert(item)
        self.bag.write(self.topics[item.kind], msgtype, item.log_ns, raw)
        self.written[item.kind] += 1

    def convert(self, item: _Item) -> tuple[str, bytes]:
        """``(ROS 2 type, CDR bytes)`` of one sample; :class:`BagError` for an undecodable one."""
        try:
            fmt = wire.detect_format(item.payload, item.encoding)
        except wire.WireError as exc:
            raise BagError(str(exc)) from None
        try:
            if item.kind == "cloud":
                if fmt == wire.FORMAT_CDR:
                    wire.decode_cloud(item.payload, wire.ENCODING_CDR, limits=self.limits,
                                      roughness_field=self.cfg.input.roughness_field)  # checked, written as is
                    return POINTCLOUD2, item.payload
                cloud = wire.decode_cloud(item.payload, item.encoding, limits=self.limits,
                                          roughness_field=self.cfg.input.roughness_field)
                return POINTCLOUD2, wire.encode_cloud_cdr(cloud.xyz, cloud.roughness, cloud.stamp_ns,
                                                                cloud.frame_id,
                                                                roughness_field=self.cfg.input.roughness_field)
            if item.kind == "pose":
                return self._pose(item, fmt)
            if fmt != wire.FORMAT_CDR:
                raise BagError(f"{self.keys[item.kind]}: expected CDR, got {fmt}")
            msgtype = cdr.OCCUPANCY_GRID if item.kind == "costmap" else cdr.GRID_MAP
            deserialize(item.payload, msgtype, self.topics[item.kind])
            return msgtype, item.payload
        except wire.WireError as exc:
            raise BagError(str(exc)) from None

    def _pose(self, item: _Item, fmt: str) -> tuple[str, bytes]:
        topic = self.topics["pose"]
        wanted = self.bag.types.get(topic)
        if fmt == wire.FORMAT_CDR:
            configured = self.cfg.input.pose_type
            if configured == "auto":
                msgtype = _cdr_pose_type(item.payload)
            else:
                msgtype = ODOMETRY if configured == "Odometry" else POSE_STAMPED
            if msgtype is None:
                raise BagError(f"{self.keys['pose']}: neither a PoseStamped nor an Odometry")
            if wanted is None or wanted == msgtype:
                wire.decode_pose(item.payload, wire.ENCODING_CDR, ros_type="Odometry" if msgtype == ODOMETRY
                                 else "PoseStamped", limits=self.limits)
                return msgtype, item.payload
        frame_id, pose = wire.decode_pose(item.payload, item.encoding, ros_type=self.cfg.input.pose_type,
                                          limits=self.limits)
        if wanted == ODOMETRY:
            return ODOMETRY, cdr.encode_odometry_cdr(pose, frame_id, self.cfg.input.vehicle_frame)
        return POSE_STAMPED, cdr.encode_pose_cdr(pose, frame_id)


def _cdr_pose_type(payload: bytes) -> str | None:
    for msgtype in (POSE_STAMPED, ODOMETRY):  # the deserialiser's size check tells them apart
        try:
            cdr.deserialize(payload, msgtype)
            return msgtype
        except Exception:
            continue
    return None
