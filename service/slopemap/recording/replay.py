"""A recorded drive into the map, offline: every cloud of a bag through the service's own pipeline.

As fast as possible, in this process: decode, pose buffer, transform to the map frame, core
update (:class:`slopemap.pipeline.Pipeline`, the same path ``slopemap serve`` runs). Writes the
final map (GridMap msgpack and PNG), a PNG every ``png_every_s`` of bag time and the run's
metrics (JSON).
"""

from __future__ import annotations

import dataclasses
import datetime
import fnmatch
import json
import logging
import math
import os
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from slopemap import render, wire
from slopemap.bag import BagError, TfTree, cdr_stamp_ns, messages
from slopemap.config import ServiceConfig
from slopemap.core.layers import LETHAL, SLOPE
from slopemap.core.pose import Pose
from slopemap.core.snapshot import MapSnapshot
from slopemap.pipeline import CloudInput, Counters, Pipeline, PoseTrack, UpdateTimes
from slopemap.recording.opened import OpenBag, bag_span


#: What an offline replay writes into its folder (:func:`write_outputs`, and the PNGs along the way).
OUTPUT_NAMES = ("map.msgpack", "map.png", "metrics.json")
OUTPUT_PNG_PATTERN = "map_*.png"


def is_replay_output(name: str) -> bool:
    """True for a file name an offline replay writes (so an earlier run's, when found in ``--out``)."""
    return name in OUTPUT_NAMES or fnmatch.fnmatchcase(name, OUTPUT_PNG_PATTERN)


@dataclasses.dataclass
class Result:
    """What an offline replay made: the final map (None if no cloud was placed), the run's
    metrics (:func:`run_metrics`) and the PNGs written along the way."""

    snapshot: MapSnapshot | None
    metrics: dict[str, Any]
    pngs: list[str]


class BagClock:
    """Nanosecond wall clock the pipeline stamps with; replays read the bag's time instead."""

    def __init__(self) -> None:
        self.now = 0

    def __call__(self) -> int:
        return self.now


class CloudHold:
    """Clouds held in bag time until the poses that place them have been read, in arrival order.

    Read as fast as possible (offline, or published at ``--rate 0``), a bag has no real time for
    the service's wait for a late pose to run in: a cloud is held instead until a pose at or after
    its stamp has been read (so it is placed by interpolation), or until the bag has gone the
    widest interpolation gap (``input.pose_max_gap_ms``) past it, when no pose can bracket it any
    more. Released clouds go to ``release(raw, source)``, in order, each before the next one is judged.

    Args:
        poses: the pose track the bag's poses are fed to.
        release: called with each released cloud's raw CDR and its source.
        counters: where ``clouds_waited_for_pose`` (held until its pose was read) and
            ``clouds_pose_wait_timeouts`` (released without one) are counted (None: nowhere).
    """

    def __init__(self, poses: PoseTrack, release: Callable[[bytes, CloudInput], None],
                 counters: Counters | None = None) -> None:
        self._poses = poses
        self._release = release
        self._counters = counters
        self._pending: deque[tuple[int, int | None, bytes, CloudInput]] = deque()  # (log time, stamp, raw, source)
        self._held = False  # the head has been judged and had to wait

    def add(self, log_ns: int, stamp_ns: int | None, raw: bytes, source: CloudInput) -> None:
        self._pending.append((log_ns, stamp_ns, raw, source))

    def flush(self, now_ns: int | None) -> None:
        """Release every cloud whose poses have been read by bag time ``now_ns`` (None: all, at the
        end of the bag). Call it before and after feeding each message read at ``now_ns``."""
        while self._pending:
            log_ns, stamp, raw, source = self._pending[0]
            if now_ns is not None and stamp is not None:
                if self._poses.has_pose_at_or_after(stamp):
                    self._count_wait("clouds_waited_for_pose")
                elif now_ns <= max(log_ns, stamp) + self._poses.max_gap_ns:
                    self._held = True
                    return
                else:
                    self._count_wait("clouds_pose_wait_timeouts")
            elif now_ns is None:
                self._count_wait("clouds_pose_wait_timeouts")
            self._pending.popleft()
            self._held = False
            self._release(raw, source)

    def _count_wait(self, name: str) -> None:
        """Count how the head's hold ended, if it was held at all."""
        if self._held and self._counters is not None:
            self._counters.add(name)


def replay_offline(source: OpenBag, *, out_dir: str | Path | None = None, png_every_s: float = 0.0,
                   png_scale: int = 3, progress: Any = None, logger: logging.Logger | None = None) -> Result:
    """Every cloud of the bag through the service's pipeline, as fast as possible.

    Each cloud topic is read as its configured source (``OpenBag.routes``: raw ones are segmented,
    each in its sensor's frame). A cloud newer than every pose is held (in bag time,
    :class:`CloudHold`) until the pose after it has been read, so offline and a ``replay --publish
    --rate 0`` place every cloud alike: by interpolation rather than by the newest pose alone.
    ``progress``, if given, is told ``update(bag_s, note)`` as the bag is read and ``finish(note)``
    (a started :class:`slopemap.cli.progress.Progress`, say).
    """
    cfg = source.cfg
    log = logger or logging.getLogger("slopemap.replay")
    counters = Counters()
    times = UpdateTimes(window=10_000_000)
    clock = BagClock()
    # No blocking for poses in real time: the hold below waits for them in bag time.
    pipeline = Pipeline(cfg, counters, times, log, wall_ns=clock, block_for_poses=False)
    sel = source.selection
    reader = source.reader
    start_ns, total_s = bag_span(reader)
    cloud_of = {c.id: source.routes[c.topic] for c in sel.cloud}
    out = Path(out_dir) if out_dir is not None else None
    pngs: list[str] = []
    next_png = png_every_s if png_every_s > 0 else math.inf
    state = {"snapshot": None, "processed": 0}
    t_wall = time.perf_counter()

    def process(raw: bytes, cloud_source: CloudInput) -> None:
        snap = pipeline.process_cloud(raw, source=cloud_source)
        if snap is not None:
            state["snapshot"] = snap
        state["processed"] += 1

    hold = CloudHold(pipeline.poses, process, counters)

    for conn, log_ns, raw in messages(reader, list(sel.cloud) + list(sel.pose)):
        clock.now = log_ns
        hold.flush(log_ns)  # the clouds whose wait ran out before this message
        if conn.id in cloud_of:
            counters.add("clouds_received")
            hold.add(log_ns, cdr_stamp_ns(raw), raw, cloud_of[conn.id])
        elif source.tf_poser is not None:
            try:
                poses = source.tf_poser.poses(tf_transforms(raw, conn.topic))
            except BagError as exc:
                counters.add("poses_received")
                counters.add("poses_rejected_bad_cdr")
                pipeline.refusals.note(str(exc))
                continue
            for pose in poses:
                pipeline.on_pose(wire.encode_pose_msgpack(pose, source.tf_poser.parent))
        else:
            pipeline.on_pose(raw)
        hold.flush(log_ns)
        bag_s = (log_ns - start_ns) / 1e9
        if out is not None and bag_s >= next_png and state["snapshot"] is not None:
            name = out / f"map_{bag_s:07.1f}s.png"
            write_map_png(state["snapshot"], name, cfg, scale=png_scale, title=f"t = {bag_s:.1f} s")
            pngs.append(str(name))
            while next_png <= bag_s:
                next_png += png_every_s
        if progress is not None:
            progress.update(bag_s, _pace(bag_s, t_wall, state["processed"]))
    hold.flush(None)
    wall_s = time.perf_counter() - t_wall
    if progress is not None:
        progress.finish(_pace(total_s, t_wall, state["processed"]))
    metrics = run_metrics(counters, times, pipeline, state["snapshot"], source, wall_s=wall_s, bag_s=total_s)
    return Result(state["snapshot"], metrics, pngs)


def _pace(bag_s: float, t_wall: float, clouds: int) -> str:
    """``x<bag time / wall time>, <n> clouds``: how fast the replay runs."""
    return f"x{bag_s / max(time.perf_counter() - t_wall, 1e-9):.1f}, {clouds} clouds"


def tf_transforms(raw: bytes, topic: str) -> list[tuple[str, str, Pose]]:
    """``(parent, child, transform)`` of each transform in one /tf message."""
    return TfTree().add_tf_message(raw, topic, static=False)


def run_metrics(counters: Counters, times: UpdateTimes, pipeline: Pipeline, snapshot: MapSnapshot | None,
                source: OpenBag, *,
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
        "bag_start_ns": bag_span(source.reader)[0],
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
        slope = snapshot.layers.get(SLOPE)
        lethal = snapshot.layers.get(LETHAL)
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


def write_map_png(snapshot: MapSnapshot, path: str | Path, cfg: ServiceConfig, *, scale: int = 3,
                  title: str | None = None) -> None:
    x, y, _ = snapshot.vehicle.position
    decor = render.Decor(scale=scale, title=title, legend=True,
                         vehicle_rc=render.vehicle_cell((x, y), snapshot.origin_m, snapshot.resolution_m),
                         vehicle_yaw_rad=snapshot.vehicle.yaw_rad, resolution_m=snapshot.resolution_m)
    image = render.render_map(dict(snapshot.layers), decor, lethal_slope_deg=cfg.core.lethal.lethal_slope_deg)
    render.write_png(str(path), image)


def final_map_title(metrics: dict[str, Any], snapshot: MapSnapshot) -> str:
    """``map.png``'s title: the bag's name, the map's seq and stamp in bag time, and the bag's time
    span (from its first message, in UTC, for its duration)."""
    start_ns = int(metrics.get("bag_start_ns") or 0)
    duration_s = float(metrics.get("bag_duration_s") or 0.0)
    at_s = (snapshot.stamp_ns - start_ns) / 1e9
    start = datetime.datetime.fromtimestamp(start_ns / 1e9, datetime.timezone.utc).strftime("%Y-%m-%d %H:%M:%S")
    return (f"{Path(str(metrics.get('bag', '?'))).name}: final map, seq {snapshot.seq}, at {at_s:.1f} s; "
            f"bag {start} UTC + {duration_s:.1f} s")


def write_outputs(result: Result, out_dir: Path, cfg: ServiceConfig, *, png_scale: int = 3) -> list[str]:
    """``map.msgpack`` (GridMap, all layers), ``map.png`` and ``metrics.json`` in ``out_dir``."""
    written = []
    if result.snapshot is not None:
        gm = out_dir / "map.msgpack"
        gm.write_bytes(wire.encode_grid_map_msgpack(result.snapshot, None, cfg.input.map_frame))
        png = out_dir / "map.png"
        write_map_png(result.snapshot, png, cfg, scale=png_scale, title=final_map_title(result.metrics,
                                                                                        result.snapshot))
        written += [str(gm), str(png)]
    metrics = dict(result.metrics, pngs=[os.path.basename(p) for p in result.pngs])
    path = out_dir / "metrics.json"
    path.write_text(json.dumps(metrics, indent=2, sort_keys=False) + "\n")
    written.append(str(path))
    return written
