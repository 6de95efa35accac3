""":class:`Pipeline`: poses and clouds in as bytes, snapshots out, every refusal counted.

Pose intake: decode, reset detection, time-ordered buffer. Cloud processing: decode, pose
lookup at the stamp, transform to the map frame, core update. Driven by plain method calls, so
the service, the offline replay and unit tests all feed it bytes and read its counters.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np

from slopemap import wire
from slopemap.config import ServiceConfig
from slopemap.core.kernels import NUMPY, Kernels
from slopemap.core.mapper import SlopeMapper
from slopemap.core.pose import PERIOD_GAPS, Pose, PoseBuffer, compose, median_gap_ns, transform_points
from slopemap.core.snapshot import MapSnapshot
from slopemap.pipeline.counters import Counters, UpdateTimes
from slopemap.pipeline.errors import Rejected
from slopemap.pipeline.ratelimit import RateLimiter
from slopemap.pipeline.sources import Source


#: Poses count as still arriving (worth waiting for) if one arrived this recently, or within
#: _FLOWING_PERIODS observed pose periods when that is longer (a slow stream).
_POSES_FLOWING_NS = 1_000_000_000
_FLOWING_PERIODS = 2
#: A cloud newer than every pose waits at most this many observed pose periods (plus
#: ``input.pose_wait_ms``) for the next: the next pose is due within one period of the newest, and
#: the half period is slack for a stream whose gaps vary.
WAIT_PERIODS = 1.5


def _encoding_text(encoding: Any) -> str | None:
    if encoding is None:
        return None
    text = str(encoding)
    return text or None


def _from(source: Source | None) -> str:
    return "" if source is None else f" from {source.name}"


def kernels_named(name: str) -> Kernels:
    """The core's loops by their ``compute.kernels`` name; ``"compiled"`` imports numba (and builds
    nothing yet: :func:`slopemap.compiled.warm_up` compiles)."""
    if name == "numpy":
        return NUMPY
    if name == "compiled":
        from slopemap import compiled

        return compiled.KERNELS
    raise ValueError(f"compute.kernels must be 'compiled' or 'numpy', got {name!r}")


class Pipeline:
    """Poses in, clouds in, snapshots out. Thread-safe between one pose caller and one cloud caller.

    Args:
        cfg: the service configuration.
        counters, times: where counts and update times go (read by the status publisher).
        logger: the service logger; bad-input warnings go through a rate limiter.
        mapper: the core (default: a :class:`SlopeMapper` of ``cfg.core``).
        wall_ns: wall clock, ns (ages in Status; whether poses are still arriving).
        block_for_poses: let :meth:`lookup_pose` block for a late pose (see :meth:`pose_wait_ns`);
            False for the offline replay, which holds each cloud in bag time by the same rule instead.
    """

    def __init__(
        self,
        cfg: ServiceConfig,
        counters: Counters,
        times: UpdateTimes,
        logger: logging.Logger,
        *,
        mapper: SlopeMapper | None = None,
        wall_ns: Callable[[], int] = time.time_ns,
        block_for_poses: bool = True,
    ) -> None:
        self.cfg = cfg
        self.counters = counters
        self.times = times
        self.log = logger
        self.limited = RateLimiter(logger, cfg.log.rate_limit_s)
        self.mapper = mapper if mapper is not None else SlopeMapper(cfg.core, kernels_named(cfg.compute.kernels))
        self._wall_ns = wall_ns
        inp = cfg.input
        self.limits = wire.DecodeLimits(max_points=inp.max_points, max_payload_bytes=inp.max_payload_bytes)
        max_gap_ns = None if inp.pose_max_gap_ms is None else int(round(inp.pose_max_gap_ms * 1e6))
        self._poses = PoseBuffer(inp.pose_buffer_len, int(round(inp.pose_tolerance_ms * 1e6)), max_gap_ns)
        self._pose_lock = threading.Lock()
        self._pose_arrived = threading.Condition(self._pose_lock)
        self._pose_wait_margin_ns = int(round(inp.pose_wait_ms * 1e6))
        #: wall-clock arrivals of the newest poses, ns: a stream can arrive slower than its stamps say
        #: (a replay below real time), and the wait must cover the gap between arrivals
        self._pose_arrivals_ns: deque[int] = deque(maxlen=PERIOD_GAPS + 1)
        self._block_for_poses = block_for_poses
        self._extrinsics = {
            frame: Pose(0, tuple(e.translation), tuple(e.rotation))  # type: ignore[arg-type]
            for frame, e in inp.extrinsics.items()
        }
        self._segmenters: dict[str, Any] = {}  # per raw source: Patchwork++ keeps state between clouds
        self._backwards_ns = int(round(cfg.reset.time_backwards_s * 1e9))
        self._reset_pending: str | None = None  # reason, set by the pose path, acted on by the worker
        self._last_cloud_stamp: int | None = None
        self.latest: MapSnapshot | None = None  # replaced whole, so readers see one consistent update
        #: ``(latest, arrival of its cloud in time.perf_counter_ns())``, replaced with ``latest``
        self.latest_timed: tuple[MapSnapshot, int] | None = None
        self.last_error: str | None = None
        self.last_cloud_wall_ns: int | None = None
        self.last_pose_wall_ns: int | None = None
        self.last_cloud_stamp_ns: int | None = None
        self.last_pose_stamp_ns: int | None = None

    # ---------------------------------------------------------------- poses (callback thread)

    def on_pose(self, payload: bytes, encoding: Any = None) -> bool:
        """Decode and buffer one pose; True if accepted. Never raises."""
        self.counters.add("poses_received")
        try:
            frame_id, pose = wire.decode_pose(payload, _encoding_text(encoding), ros_type=self.cfg.input.pose_type,
                                              limits=self.limits)
            if frame_id != self.cfg.input.map_frame:
                raise Rejected("wrong_frame", f"pose frame_id is {frame_id!r}, expected the map frame "
                                              f"{self.cfg.input.map_frame!r}")
            if not all(math.isfinite(v) for v in (*pose.position, *pose.orientation)):
                raise Rejected("non_finite", "pose has a NaN or infinite value")
        except wire.WireError as exc:  # Rejected included
            self.counters.add(f"poses_rejected_{exc.reason}")
            self._error(f"pose_{exc.reason}", f"pose rejected: {exc}")
            return False
        with self._pose_lock:
            latest = self._poses.latest
            reason = None
            if latest is not None:
                if pose.stamp_ns < latest.stamp_ns - self._backwards_ns:
                    reason = "time_backwards"
                    detail = f"pose stamp went back {(latest.stamp_ns - pose.stamp_ns) / 1e9:.3f} s"
                elif pose.stamp_ns >= latest.stamp_ns:
                    jump = math.dist(pose.position, latest.position)
                    if jump > self.cfg.reset.pose_jump_m:
                        reason = "pose_jump"
                        detail = f"pose jumped {jump:.2f} m in {(pose.stamp_ns - latest.stamp_ns) / 1e9:.3f} s"
            if reason is not None:
                self._poses.clear()
                self._reset_pending = reason
            self._poses.add(pose)
            self.last_pose_stamp_ns = self._poses.latest.stamp_ns  # type: ignore[union-attr]
            self.last_pose_wall_ns = self._wall_ns()
            self._pose_arrivals_ns.append(self.last_pose_wall_ns)
            self._pose_arrived.notify_all()
        if reason is not None:
            self.log.warning("map reset requested (%s): %s", reason, detail)
        return True

    def pose_wait_ns(self, stamp_ns: int) -> int:
        """How long a cloud stamped ``stamp_ns`` would wait now for a pose at or after its stamp, ns
        (0: it would not wait).

        A cloud can overtake the pose published after it: a large sample is delivered ahead of
        small ones, and a slow pose stream (5 Hz odometry) publishes the next pose up to a period
        after the cloud. So a cloud newer than every buffered pose (or any cloud, once a reset has
        emptied the buffer) waits while poses are still arriving (one arrived, wall clock, within
        ``max(1 s, 2 periods)``) and the next pose could still bracket it (the cloud is at most the
        max gap past the newest pose), for at most
        ``1.5 x the pose period + input.pose_wait_ms``. The period is the observed gap between
        pose stamps (:func:`median_gap_ns`; the max gap until it is observed), or between their
        arrivals when that is longer. ``input.pose_wait_ms`` 0 turns waiting off.
        """
        with self._pose_lock:
            return self._pose_wait_ns(stamp_ns)

    def _pose_wait_ns(self, stamp_ns: int) -> int:
        """:meth:`pose_wait_ns`, with the pose lock held."""
        latest = self._poses.latest
        if self._pose_wait_margin_ns <= 0 or (latest is not None and stamp_ns <= latest.stamp_ns):
            return 0
        max_gap_ns = self._poses.max_gap_ns
        if latest is not None and stamp_ns - latest.stamp_ns > max_gap_ns:
            return 0  # no next pose could bracket it; waiting would only hold up the clouds behind it
        period_ns = max(self._poses.period_ns or max_gap_ns, median_gap_ns(list(self._pose_arrivals_ns)) or 0)
        arrived_ns = self.last_pose_wall_ns
        if arrived_ns is None or self._wall_ns() - arrived_ns >= max(_POSES_FLOWING_NS, _FLOWING_PERIODS * period_ns):
            return 0  # the pose stream has stopped: nothing to wait for
        return int(WAIT_PERIODS * period_ns) + self._pose_wait_margin_ns

    def lookup_pose(self, stamp_ns: int) -> Pose | None:
        """The vehicle pose at ``stamp_ns``, or None (refuse the cloud).

        Interpolated between two poses that bracket the stamp at most the max gap apart
        (``input.pose_max_gap_ms``, derived from the pose period if unset), else the nearest pose
        within ``input.pose_tolerance_ms``. A cloud newer than every pose first waits for the next
        pose (:meth:`pose_wait_ns`); after the wait it takes what the buffer then gives.
        """
        with self._pose_lock:
            wait_ns = self._pose_wait_ns(stamp_ns) if self._block_for_poses else 0
            if wait_ns <= 0:
                return self._poses.lookup(stamp_ns)
            fallback = self._poses.lookup(stamp_ns)
            arrived = self._pose_arrived.wait_for(lambda: self._has_pose_at_or_after(stamp_ns), wait_ns / 1e9)
            self.counters.add("clouds_waited_for_pose" if arrived else "clouds_pose_wait_timeouts")
            found = self._poses.lookup(stamp_ns)
            # A pose or time jump may have cleared the buffer meanwhile: keep what the cloud
            # arrived with rather than refusing it.
            return found if found is not None else fallback

    def has_pose_at_or_after(self, stamp_ns: int) -> bool:
        """True once a buffered pose is at or after ``stamp_ns``: what a waiting cloud waits for."""
        with self._pose_lock:
            return self._has_pose_at_or_after(stamp_ns)

    def _has_pose_at_or_after(self, stamp_ns: int) -> bool:
        latest = self._poses.latest
        return latest is not None and latest.stamp_ns >= stamp_ns

    # ---------------------------------------------------------------- clouds (callback thread)

    def screen_cloud(self, payload: bytes, encoding: Any = None, source: Source | None = None) -> bool:
        """Cheap checks before the latest-only slot (size, format bytes); False if refused.

        Run in the subscriber callback, so a flood of junk cannot push valid clouds out of the
        one-item slot. Counted (in total and for ``source``) and logged like any rejection. Never
        raises.
        """
        try:
            self.limits.check_payload(payload)
            wire.detect_format(payload, _encoding_text(encoding))
        except wire.WireError as exc:
            self.counters.add(f"clouds_rejected_{exc.reason}", source=None if source is None else source.name)
            self._error(f"cloud_{exc.reason}", f"cloud rejected{_from(source)}: {exc}")
            return False
        return True

    # ---------------------------------------------------------------- clouds (worker thread)

    def process_cloud(self, payload: bytes, encoding: Any = None, *, received_ns: int | None = None,
                      source: Source | None = None) -> MapSnapshot | None:
        """Decode, place and fuse one cloud; the new snapshot, or None if rejected. Never raises.

        ``received_ns``: arrival of the cloud, ``time.perf_counter_ns()`` (default: now); the age
        of the map is counted from it. ``source``: the cloud source it came from (its frame and
        extrinsic overrides apply, and it is counted for it too).
        """
        t0 = time.perf_counter()
        if received_ns is None:
            received_ns = time.perf_counter_ns()
        name = None if source is None else source.name
        try:
            snapshot = self._process(payload, encoding, source)
        except wire.WireError as exc:  # Rejected included
            self.counters.add(f"clouds_rejected_{exc.reason}", source=name)
            self._error(f"cloud_{exc.reason}", f"cloud rejected{_from(source)}: {exc}")
            return None
        except Exception as exc:  # a bug in the core must not end the service
            self.counters.add("clouds_rejected_internal_error", source=name)
            self.last_error = f"internal_error: {type(exc).__name__}: {exc}"
            self.log.exception("cloud processing failed")
            return None
        self.times.add((time.perf_counter() - t0) * 1e3)
        self.counters.add("clouds_processed", source=name)
        self.latest_timed = (snapshot, received_ns)
        self.latest = snapshot
        return snapshot

    def _process(self, payload: bytes, encoding: Any, source: Source | None = None) -> MapSnapshot:
        inp = self.cfg.input
        cloud = wire.decode_cloud(payload, _encoding_text(encoding), limits=self.limits,
                                  roughness_field=inp.roughness_field)
        self.last_cloud_wall_ns = self._wall_ns()
        self._apply_resets(cloud.stamp_ns)
        frame = cloud.frame_id if source is None or source.frame is None else source.frame
        extrinsic = source.extrinsic if source is not None and source.extrinsic is not None \
            else self._extrinsics.get(frame)
        if frame != inp.map_frame and frame != inp.vehicle_frame and extrinsic is None:
            raise Rejected("unknown_frame", f"cloud frame_id {frame!r} is neither the map frame {inp.map_frame!r}, "
                                            f"the vehicle frame {inp.vehicle_frame!r} nor a frame with an extrinsic")
        vehicle = self.lookup_pose(cloud.stamp_ns)
        if vehicle is None:
            raise Rejected("no_pose", f"no pose within {inp.pose_tolerance_ms:g} ms of the cloud stamp "
                                      f"{cloud.stamp_ns} ns, and no two poses bracket it within "
                                      f"{self._poses.max_gap_ns / 1e6:g} ms (input.pose_max_gap_ms)")
        xyz, roughness, obstacles = cloud.xyz, cloud.roughness, None
        if source is not None and source.kind == "raw":
            xyz, roughness, obstacles = self._ground_of(source, frame, extrinsic, xyz, roughness)
        sensor_xy = None  # the measurement variance grows with distance from the sensor, where known
        if frame == inp.vehicle_frame:
            xyz = transform_points(xyz, vehicle)
        elif frame != inp.map_frame:
            sensor = compose(vehicle, extrinsic)
            xyz = transform_points(xyz, sensor)
            sensor_xy = (sensor.position[0], sensor.position[1])
            if obstacles is not None:
                obstacles = transform_points(obstacles, sensor)
        self._last_cloud_stamp = cloud.stamp_ns if self._last_cloud_stamp is None \
            else max(self._last_cloud_stamp, cloud.stamp_ns)
        self.last_cloud_stamp_ns = cloud.stamp_ns
        return self.mapper.update(np.asarray(xyz), roughness, vehicle, sensor_xy_m=sensor_xy,
                                  obstacle_xyz_map=None if obstacles is None else np.asarray(obstacles))

    def _ground_of(self, source: Source, frame: str, extrinsic: Pose | None, xyz: np.ndarray,
                   roughness: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """The ground points of a raw cloud (in its sensor's frame) and their roughness, segmented,
        and the obstacle points (non-ground, at least ``obstacle_min_m`` above the ground), None
        unless ``core.obstacles.enabled``; the rest never reaches the slope map."""
        inp = self.cfg.input
        if extrinsic is None:
            raise Rejected("raw_not_in_sensor_frame", f"raw cloud frame_id {frame!r} is the map or vehicle frame: "
                                                      "a raw cloud must be in its sensor's frame, with an extrinsic")
        params = inp.ground_segmentation
        height = params.sensor_height_m if params.sensor_height_m is not None else float(extrinsic.position[2])
        if not height > 0:
            raise Rejected("raw_no_sensor_height", f"the sensor of {source.name} is {height:g} m above the vehicle "
                                                   "frame; set input.ground_segmentation.sensor_height_m")
        segmenter = self._segmenters.get(source.name)
        if segmenter is None:
            from slopemap.segment import make_segmenter  # Patchwork++ only where raw clouds are configured

            segmenter = self._segmenters[source.name] = make_segmenter(params)
        seg = segmenter.segment(np.asarray(xyz, np.float32), height)
        self.counters.add("points_segmented_ground", int(seg.ground.sum()), source=source.name)
        self.counters.add("points_segmented_other", int((~seg.ground).sum()), source=source.name)
        self.counters.add("points_refined_off", seg.refined_off, source=source.name)
        obstacles = (np.compress(seg.obstacles(params.obstacle_min_m), xyz, axis=0)
                     if self.cfg.core.obstacles.enabled else None)
        # np.compress: a row gather several times faster than boolean indexing of an (N, 3) array
        return np.compress(seg.ground, xyz, axis=0), None if roughness is None else roughness[seg.ground], obstacles

    def _apply_resets(self, stamp_ns: int) -> None:
        with self._pose_lock:
            reason, self._reset_pending = self._reset_pending, None
        if reason is None and self._last_cloud_stamp is not None \
                and stamp_ns < self._last_cloud_stamp - self._backwards_ns:
            reason = "time_backwards"
            self.log.warning("map reset requested (time_backwards): cloud stamp went back %.3f s",
                             (self._last_cloud_stamp - stamp_ns) / 1e9)
            with self._pose_lock:  # the buffered poses belong to the time before the jump
                self._poses.clear()
        if reason is None:
            return
        self.reset(reason)

    def reset(self, reason: str) -> None:
        """Discard the map (worker thread only)."""
        self.mapper.reset()
        self._last_cloud_stamp = None
        self.latest_timed = None
        self.latest = None
        self.counters.add("map_resets")
        self.counters.add(f"map_resets_{reason}")
        self.log.warning("map reset (%s)", reason)

    # ---------------------------------------------------------------- helpers

    def _error(self, key: str, text: str) -> None:
        self.last_error = text
        self.limited.warning(key, "%s", text)

    def ages_s(self) -> tuple[float | None, float | None]:
        """Seconds since the newest cloud and pose arrived (wall clock), None before the first."""
        now = self._wall_ns()
        cloud = None if self.last_cloud_wall_ns is None else max(0.0, (now - self.last_cloud_wall_ns) / 1e9)
        pose = None if self.last_pose_wall_ns is None else max(0.0, (now - self.last_pose_wall_ns) / 1e9)
        return cloud, pose
