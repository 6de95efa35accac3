"""`slopemap replay BAG`: a recorded drive (rosbag2, .db3 or .mcap) into the slope map.

Two modes:

- default: in this process, as fast as possible, through the service's own path (decode, pose
  buffer, transform to the map frame, core update: :class:`slopemap.service.worker.Pipeline`);
  writes the final map (GridMap msgpack and PNG), a PNG every ``--png-every`` s of bag time and
  the run's metrics (JSON) into ``--out``.
- ``--publish``: into Zenoh at ``--rate`` times real time, for a running service: the bag's raw
  CDR on the service's cloud and pose keys, exactly as zenoh-bridge-ros2dds carries them (no
  encoding); poses taken from /tf go out as msgpack Pose (or CDR PoseStamped, ``--tf-format cdr``).

Poses come from ``--pose-topic`` (PoseStamped or Odometry) or ``--tf PARENT CHILD``; with neither,
from the bag's one Odometry/PoseStamped topic, else from /tf. The pose source's frames become the
map and vehicle frames (Odometry: ``header.frame_id`` and ``child_frame_id``; --tf: PARENT and
CHILD; PoseStamped: ``header.frame_id`` and the configured vehicle frame). Clouds in a sensor frame
use the static transforms of /tf_static, chained up to the vehicle frame.

Exit codes: 0 done, 1 a Zenoh failure, 2 a bad bag, option or configuration (one line on stderr).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import os
import signal
import sys
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from slopemap.bagio import BagError

PROG = "slopemap replay"


# ---------------------------------------------------------------------------------------------
# Progress


class Progress:
    """A one-line progress bar of bag time on a TTY; a few short plain lines otherwise."""

    def __init__(self, total_s: float, *, stream: TextIO | None = None, enabled: bool = True) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.total_s = max(total_s, 1e-9)
        self.enabled = enabled
        self.tty = enabled and bool(getattr(self.stream, "isatty", lambda: False)())
        self.t0 = time.monotonic()
        self._last_draw = 0.0
        self._next_quarter = 0.25

    def update(self, bag_s: float, clouds: int, *, final: bool = False) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        wall = max(now - self.t0, 1e-9)
        frac = min(1.0, max(0.0, bag_s / self.total_s))
        if self.tty:
            if not final and now - self._last_draw < 0.1:
                return
            self._last_draw = now
            width = 24
            fill = int(round(frac * width))
            bar = "#" * fill + "-" * (width - fill)
            self.stream.write(f"\r[{bar}] {bag_s:7.1f}/{self.total_s:.1f} s  x{bag_s / wall:5.1f}  "
                              f"{clouds} clouds" + ("\n" if final else ""))
            self.stream.flush()
            return
        if final or frac >= self._next_quarter:
            while frac >= self._next_quarter:
                self._next_quarter += 0.25
            self.stream.write(f"replay {frac * 100:3.0f}%  bag {bag_s:.1f}/{self.total_s:.1f} s  "
                              f"x{bag_s / wall:.1f}  {clouds} clouds\n")
            self.stream.flush()


# ---------------------------------------------------------------------------------------------
# Bag -> configuration


@dataclasses.dataclass
class Source:
    """A bag opened for replay: the reader, the chosen topics, the frames and the static sensors."""

    reader: Any
    selection: Any
    cfg: Any  # ServiceConfig with the bag's frames, pose type and /tf_static extrinsics
    tf_poser: Any  # bagio.TfPoser or None
    extrinsics: dict[str, Any]  # frame -> core Pose (sensor in the vehicle frame)
    notes: list[str]

    def close(self) -> None:
        try:
            self.reader.close()
        except Exception:
            pass


def _first_message(reader: Any, connections: list[Any], msgtype: str, topic: str) -> Any | None:
    from slopemap import bagio

    for _, _, raw in bagio.messages(reader, connections):
        return bagio.deserialize(raw, msgtype, topic)
    return None


def open_source(path: str | Path, cfg: Any, *, cloud_topic: str | None = None, pose_topic: str | None = None,
                tf: list[str] | None = None) -> Source:
    """Open ``path``, choose the topics and adapt ``cfg`` to the bag's frames. Raises BagError."""
    from slopemap import bagio
    from slopemap.config import Extrinsic

    reader = bagio.open_bag(path)
    try:
        inp = cfg.input
        sel = bagio.select_topics(reader, cloud_topic=cloud_topic, pose_topic=pose_topic, tf=tf,
                                  default_frames=(inp.map_frame, inp.vehicle_frame))
        notes: list[str] = []
        map_frame, vehicle_frame = inp.map_frame, inp.vehicle_frame
        pose_type = inp.pose_type
        tf_poser = None
        if sel.pose_topic is not None:
            first = _first_message(reader, sel.pose, sel.pose_type, sel.pose_topic)
            if first is None:
                raise BagError(f"{sel.pose_topic}: the pose topic has no messages")
            map_frame = bagio.strip_frame(first.header.frame_id) or map_frame
            if sel.pose_type == bagio.ODOMETRY:
                vehicle_frame = bagio.strip_frame(first.child_frame_id) or vehicle_frame
                pose_type = "Odometry"
            else:
                pose_type = "PoseStamped"
            notes.append(f"poses: {sel.pose_topic} ({sel.pose_type.rsplit('/', 1)[-1]}), "
                         f"{map_frame} -> {vehicle_frame}")
            tree = bagio.read_tf_tree(reader, sel.tf_static)
        else:
            tree = bagio.read_tf_tree(reader, sel.tf_static, sel.pose)
            map_frame, vehicle_frame = sel.tf_frames
            tf_poser = bagio.TfPoser(tree, map_frame, vehicle_frame)
            notes.append(f"poses: /tf {map_frame} -> {vehicle_frame}")
        if map_frame == vehicle_frame:
            raise BagError(f"the pose source's frames are both {map_frame!r}")
        statics = tree.static_extrinsics(vehicle_frame, exclude=(map_frame,))
        extrinsics = dict(inp.extrinsics)
        for frame, pose in statics.items():
            if frame not in extrinsics:  # a configured extrinsic wins over the bag's
                extrinsics[frame] = Extrinsic(translation=tuple(pose.position), rotation=tuple(pose.orientation))
        extrinsics.pop(map_frame, None)
        extrinsics.pop(vehicle_frame, None)
        new_input = inp.model_copy(update={"map_frame": map_frame, "vehicle_frame": vehicle_frame,
                                           "pose_type": pose_type, "extrinsics": extrinsics})
        notes.insert(0, f"clouds: {sel.cloud_topic}")
        if statics:
            notes.append("static sensor frames: " + ", ".join(sorted(statics)))
        return Source(reader, sel, cfg.model_copy(update={"input": new_input}), tf_poser, statics, notes)
    except BaseException:
        reader.close()
        raise


def _bag_span(reader: Any) -> tuple[int, float]:
    try:
        return int(reader.start_time), max(0.0, reader.duration / 1e9)
    except Exception:
        return 0, 0.0


# ---------------------------------------------------------------------------------------------
# Offline replay


@dataclasses.dataclass
class Result:
    snapshot: Any  # MapSnapshot or None
    metrics: dict[str, Any]
    pngs: list[str]


class _Clock:
    """Nanosecond wall clock the pipeline stamps with; replays read the bag's time instead."""

    def __init__(self) -> None:
        self.now = 0

    def __call__(self) -> int:
        return self.now


def replay_offline(source: Source, *, out_dir: str | Path | None = None, png_every_s: float = 0.0,
                   png_scale: int = 3, progress: Progress | None = None,
                   logger: logging.Logger | None = None) -> Result:
    """Every cloud of the bag through the service's pipeline, as fast as possible.

    A cloud waits (in bag time, at most the pose tolerance) until a pose at or after its stamp
    has been read, so it is placed by interpolation rather than by the newest pose alone.
    """
    from slopemap import bagio, wire
    from slopemap.service.status import Counters, UpdateTimes
    from slopemap.service.worker import Pipeline

    cfg = source.cfg
    log = logger or logging.getLogger("slopemap.replay")
    counters = Counters()
    times = UpdateTimes(window=10_000_000)
    clock = _Clock()
    pipeline = Pipeline(cfg, counters, times, log, wall_ns=clock)
    sel = source.selection
    reader = source.reader
    start_ns, total_s = _bag_span(reader)
    cloud_ids = {c.id for c in sel.cloud}
    hold_ns = int(round(cfg.input.pose_tolerance_ms * 1e6))
    pending: deque[tuple[int, int | None, bytes]] = deque()  # (log time, stamp, raw)
    out = Path(out_dir) if out_dir is not None else None
    pngs: list[str] = []
    next_png = png_every_s if png_every_s > 0 else math.inf
    state = {"snapshot": None, "processed": 0}
    t_wall = time.perf_counter()

    def process(raw: bytes) -> None:
        snap = pipeline.process_cloud(raw)
        if snap is not None:
            state["snapshot"] = snap
        state["processed"] += 1

    def flush(now_ns: int | None) -> None:
        while pending:
            log_ns, stamp, raw = pending[0]
            latest = pipeline.last_pose_stamp_ns
            ready = now_ns is None or stamp is None or (latest is not None and latest >= stamp) \
                or now_ns - log_ns > hold_ns
            if not ready:
                return
            pending.popleft()
            process(raw)

    for conn, log_ns, raw in bagio.messages(reader, list(sel.cloud) + list(sel.pose)):
        clock.now = log_ns
        if conn.id in cloud_ids:
            counters.add("clouds_received")
            pending.append((log_ns, bagio.cdr_stamp_ns(raw), raw))
        elif source.tf_poser is not None:
            try:
                poses = source.tf_poser.poses(_tf_transforms(raw, conn.topic))
            except BagError as exc:
                counters.add("poses_received")
                counters.add("poses_rejected_bad_cdr")
                pipeline.last_error = str(exc)
                continue
            for pose in poses:
                pipeline.on_pose(wire.encode_pose_msgpack(pose, source.tf_poser.parent))
        else:
            pipeline.on_pose(raw)
        flush(log_ns)
        bag_s = (log_ns - start_ns) / 1e9
        if out is not None and bag_s >= next_png and state["snapshot"] is not None:
            name = out / f"map_{bag_s:07.1f}s.png"
            write_map_png(state["snapshot"], name, cfg, scale=png_scale, title=f"t = {bag_s:.1f} s")
            pngs.append(str(name))
            while next_png <= bag_s:
                next_png += png_every_s
        if progress is not None:
            progress.update(bag_s, state["processed"])
    flush(None)
    wall_s = time.perf_counter() - t_wall
    if progress is not None:
        progress.update(total_s, state["processed"], final=True)
    metrics = run_metrics(counters, times, pipeline, state["snapshot"], source, wall_s=wall_s, bag_s=total_s)
    return Result(state["snapshot"], metrics, pngs)


def _tf_transforms(raw: bytes, topic: str) -> list[Any]:
    from slopemap.bagio import TfTree

    return TfTree().add_tf_message(raw, topic, static=False)


def run_metrics(counters: Any, times: Any, pipeline: Any, snapshot: Any, source: Source, *,
                wall_s: float, bag_s: float) -> dict[str, Any]:
    """The run as JSON-ready numbers: clouds, rejections by reason, drops, update times, the map."""
    c = counters.snapshot()

    def by_prefix(prefix: str) -> dict[str, int]:
        return {k[len(prefix):]: v for k, v in sorted(c.items()) if k.startswith(prefix) and v}

    summary = times.summary()
    update = {k: summary[k] for k in ("p50", "p95", "max")}
    out: dict[str, Any] = {
        "bag": str(source.reader.path),
        "cloud_topic": source.selection.cloud_topic,
        "pose_source": source.selection.pose_topic or
        f"/tf {source.selection.tf_frames[0]} -> {source.selection.tf_frames[1]}",
        "map_frame": source.cfg.input.map_frame,
        "vehicle_frame": source.cfg.input.vehicle_frame,
        "static_frames": sorted(source.extrinsics),
        "bag_duration_s": round(bag_s, 6),
        "wall_s": round(wall_s, 6),
        "speed_x": round(bag_s / wall_s, 3) if wall_s > 0 else None,
        "clouds": {
            "received": c.get("clouds_received", 0),
            "processed": c.get("clouds_processed", 0),
            "rejected": by_prefix("clouds_rejected_"),
            "dropped": c.get("clouds_dropped_overload", 0),
        },
        "poses": {"received": c.get("poses_received", 0), "rejected": by_prefix("poses_rejected_")},
        "map_resets": by_prefix("map_resets_"),
        "update_ms": update,
        "last_error": pipeline.last_error,
    }
    if snapshot is not None:
        from slopemap.core import layers as L

        slope = snapshot.layers.get(L.SLOPE)
        lethal = snapshot.layers.get(L.LETHAL)
        out["map"] = {
            "seq": snapshot.seq,
            "stamp_ns": snapshot.stamp_ns,
            "shape": list(snapshot.shape),
            "resolution_m": snapshot.resolution_m,
            "origin_m": list(snapshot.origin_m),
            "slope_known_fraction": None if slope is None else float(np.isfinite(slope).mean()),
            "lethal_cells": None if lethal is None else int((np.asarray(lethal) == 1).sum()),
        }
    else:
        out["map"] = None
    return out


def write_map_png(snapshot: Any, path: str | Path, cfg: Any, *, scale: int = 3, title: str | None = None) -> None:
    from slopemap import render

    r = snapshot.resolution_m
    ox, oy = snapshot.origin_m
    x, y, _ = snapshot.vehicle.position
    image = render.render_map(dict(snapshot.layers), lethal_slope_deg=cfg.core.lethal.lethal_slope_deg, scale=scale,
                              vehicle_rc=((y - oy) / r - 0.5, (x - ox) / r - 0.5),
                              vehicle_yaw_rad=snapshot.vehicle.yaw_rad, title=title, legend=True)
    render.write_png(str(path), image)


def write_outputs(result: Result, out_dir: Path, cfg: Any, *, png_scale: int = 3) -> list[str]:
    """``map.msgpack`` (GridMap, all layers), ``map.png`` and ``metrics.json`` in ``out_dir``."""
    from slopemap import wire

    written = []
    if result.snapshot is not None:
        gm = out_dir / "map.msgpack"
        gm.write_bytes(wire.encode_gridmap(result.snapshot, None, cfg.input.map_frame))
        png = out_dir / "map.png"
        write_map_png(result.snapshot, png, cfg, scale=png_scale, title=f"final map, seq {result.snapshot.seq}")
        written += [str(gm), str(png)]
    metrics = dict(result.metrics, pngs=[os.path.basename(p) for p in result.pngs])
    path = out_dir / "metrics.json"
    path.write_text(json.dumps(metrics, indent=2, sort_keys=False) + "\n")
    written.append(str(path))
    return written


# ---------------------------------------------------------------------------------------------
# Publishing into a running system


def publish(source: Source, session: Any, keys: dict[str, str], *, rate: float = 1.0, tf_format: str = "msgpack",
            wait_s: float = 5.0, stop: threading.Event | None = None, progress: Progress | None = None,
            logger: logging.Logger | None = None) -> dict[str, int]:
    """Put the bag's clouds and poses on ``keys["cloud"]`` / ``keys["pose"]`` at ``rate`` x real time
    (``rate`` 0: as fast as possible). Returns the number of samples put per kind."""
    import zenoh

    from slopemap import bagio, wire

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
        start_ns, total_s = _bag_span(source.reader)
        counts = {"clouds": 0, "poses": 0}
        wall0 = time.monotonic()
        msgpack_enc = zenoh.Encoding("application/msgpack")
        first_cloud = True
        for conn, log_ns, raw in bagio.messages(source.reader, list(sel.cloud) + list(sel.pose)):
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
                for pose in source.tf_poser.poses(_tf_transforms(raw, conn.topic)):
                    if tf_format == "cdr":
                        pose_pub.put(wire.encode_pose_cdr(pose, source.tf_poser.parent))
                    else:
                        pose_pub.put(wire.encode_pose_msgpack(pose, source.tf_poser.parent), encoding=msgpack_enc)
                    counts["poses"] += 1
            else:
                pose_pub.put(raw)
                counts["poses"] += 1
            if progress is not None:
                progress.update(bag_s, counts["clouds"])
        if progress is not None:
            progress.update(total_s if not stop.is_set() else 0.0, counts["clouds"], final=True)
        return counts
    finally:
        cloud_pub.undeclare()
        pose_pub.undeclare()


def _note_cloud_frame(raw: bytes, source: Source, log: logging.Logger) -> None:
    """Say what the running service must be configured with to place these clouds."""
    from slopemap import wire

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


# ---------------------------------------------------------------------------------------------
# CLI


def configure(parser: argparse.ArgumentParser) -> None:
    from slopemap.configcli import add_config_flags

    parser.add_argument("bag", metavar="BAG", help="rosbag2 folder, or its .db3 / .mcap file")
    g = parser.add_argument_group("topics")
    g.add_argument("--cloud-topic", metavar="TOPIC", help="sensor_msgs/PointCloud2 topic (default: the only one)")
    g.add_argument("--pose-topic", metavar="TOPIC", help="geometry_msgs/PoseStamped or nav_msgs/Odometry topic "
                                                         "(default: the only one, else /tf)")
    g.add_argument("--tf", nargs=2, metavar=("PARENT", "CHILD"),
                   help="take vehicle poses from /tf, the transform of CHILD (vehicle) in PARENT (map)")
    o = parser.add_argument_group("offline (default)")
    o.add_argument("--out", metavar="DIR", help="write map.msgpack, map.png, metrics.json (and PNGs) here "
                                                "(default: replay-<bag name>)")
    o.add_argument("--png-every", type=float, default=0.0, metavar="S",
                   help="also render the map every S seconds of bag time (default: only the final map)")
    o.add_argument("--scale", type=int, default=3, help="pixels per cell in the PNGs (default 3)")
    p = parser.add_argument_group("publishing into a running service")
    p.add_argument("--publish", action="store_true", help="publish into Zenoh in real time instead")
    p.add_argument("--rate", type=float, default=1.0, help="times real time (default 1; 0 = as fast as possible)")
    p.add_argument("--tf-format", choices=("msgpack", "cdr"), default="msgpack",
                   help="poses from /tf as msgpack Pose or CDR PoseStamped (default msgpack)")
    p.add_argument("--wait", type=float, default=5.0, metavar="S",
                   help="wait up to S seconds for the service's subscribers (default 5)")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    add_config_flags(parser)


def _fail(text: str) -> int:
    from slopemap.configcli import fail

    return fail(PROG, text)


def run(args: argparse.Namespace) -> int:
    from slopemap.config import ConfigError
    from slopemap.configcli import load_from_args
    from slopemap.service.logutil import setup_logging

    try:
        cfg = load_from_args(args).config
    except ConfigError as exc:
        return _fail(str(exc))
    if args.rate < 0 or not math.isfinite(args.rate):
        return _fail(f"--rate must be >= 0, got {args.rate}")
    if args.png_every < 0:
        return _fail(f"--png-every must be >= 0 s, got {args.png_every}")
    if args.scale < 1:
        return _fail(f"--scale must be >= 1, got {args.scale}")
    logger = setup_logging("WARNING" if args.quiet else cfg.log.level)
    try:
        source = open_source(args.bag, cfg, cloud_topic=args.cloud_topic, pose_topic=args.pose_topic, tf=args.tf)
    except BagError as exc:
        return _fail(str(exc))
    try:
        if not args.quiet:
            for note in source.notes:
                print(f"{PROG}: {note}", file=sys.stderr)
        _, total_s = _bag_span(source.reader)
        progress = Progress(total_s, enabled=not args.quiet)
        if args.publish:
            return _run_publish(args, cfg, source, progress, logger)
        out = Path(args.out or f"replay-{Path(args.bag).resolve().name}")
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            return _fail(f"--out {out}: {exc.strerror or exc}")
        try:
            result = replay_offline(source, out_dir=out, png_every_s=args.png_every, png_scale=args.scale,
                                    progress=progress, logger=logger)
        except BagError as exc:
            return _fail(str(exc))
        written = write_outputs(result, out, source.cfg, png_scale=args.scale)
        m = result.metrics
        rejected = ", ".join(f"{k} {v}" for k, v in m["clouds"]["rejected"].items()) or "none"
        print(f"{PROG}: {m['clouds']['processed']}/{m['clouds']['received']} clouds mapped (rejected: {rejected}); "
              f"update p50 {_ms(m['update_ms']['p50'])} p95 {_ms(m['update_ms']['p95'])} ms; "
              f"wrote {len(written) + len(result.pngs)} files to {out}", file=sys.stderr)
        if result.snapshot is None:
            print(f"{PROG}: no map: no cloud could be placed ({m['last_error'] or 'no clouds'})", file=sys.stderr)
            return 2
        return 0
    finally:
        source.close()


def _ms(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f}"


def _run_publish(args: argparse.Namespace, cfg: Any, source: Source, progress: Progress,
                 logger: logging.Logger) -> int:
    from slopemap.configcli import open_session
    from slopemap.service.session import build_zenoh_config, client_section

    try:
        conf = build_zenoh_config(client_section(cfg.zenoh))
    except ValueError as exc:
        return _fail(str(exc))
    stop = threading.Event()

    def on_signal(_signum: int, _frame: object) -> None:
        stop.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        session = open_session(PROG, conf)
        if session is None:
            return 1
        try:
            counts = publish(source, session, cfg.keys.resolved(), rate=args.rate, tf_format=args.tf_format,
                             wait_s=args.wait, stop=stop, progress=progress, logger=logger)
        except BagError as exc:
            return _fail(str(exc))
        finally:
            session.close()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    keys = cfg.keys.resolved()
    print(f"{PROG}: published {counts['clouds']} clouds on {keys['cloud']} and {counts['poses']} poses on "
          f"{keys['pose']}" + (" (interrupted)" if stop.is_set() else ""), file=sys.stderr)
    return 130 if stop.is_set() else 0
