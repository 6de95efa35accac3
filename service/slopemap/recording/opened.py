"""A bag opened for replay: its cloud and pose topics, its frames, and the configuration adapted to them.

Poses come from ``pose_topic`` (PoseStamped or Odometry) or ``tf=(PARENT, CHILD)``; with neither,
from the bag's one Odometry/PoseStamped topic, else from /tf. The pose source's frames become the
map and vehicle frames (Odometry: ``header.frame_id`` and ``child_frame_id``; /tf: PARENT and
CHILD; PoseStamped: ``header.frame_id`` and the configured vehicle frame). Clouds in a sensor frame
use the static transforms of /tf_static, chained up to the vehicle frame.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from slopemap.bag import (
    ODOMETRY,
    BagError,
    Selection,
    TfPoser,
    deserialize,
    messages,
    open_bag,
    read_tf_tree,
    select_topics,
    strip_frame,
)
from slopemap.bag.reader import POINTCLOUD2
from slopemap.config import Extrinsic, ServiceConfig
from slopemap.core.pose import Pose
from slopemap.pipeline import CloudInput, sources_of
from slopemap.recording.routes import route_clouds


@dataclasses.dataclass
class OpenBag:
    """A bag opened for replay: the reader, the chosen topics, the cloud source of each cloud topic,
    the frames and the static sensors."""

    reader: Any
    selection: Selection
    routes: dict[str, CloudInput]  # cloud topic -> the source its clouds are (kind, frame, extrinsic)
    cfg: ServiceConfig  # with the bag's frames, pose type and /tf_static extrinsics
    tf_poser: TfPoser | None  # poses from /tf, when the bag has no pose topic
    extrinsics: dict[str, Pose]  # frame -> sensor pose in the vehicle frame, from /tf_static
    notes: list[str]

    def close(self) -> None:
        try:
            self.reader.close()
        except Exception:
            pass

    def __enter__(self) -> OpenBag:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _first_message(reader: Any, connections: list[Any], msgtype: str, topic: str) -> Any | None:
    for _, _, raw in messages(reader, connections):
        return deserialize(raw, msgtype, topic)
    return None


def open_for_replay(path: str | Path, cfg: ServiceConfig, *, cloud_topic: str | None = None, pose_topic: str | None = None,
                tf: list[str] | None = None) -> OpenBag:
    """Open ``path``, choose the topics and adapt ``cfg`` to the bag's frames. Raises BagError."""
    reader = open_bag(path)
    try:
        inp = cfg.input
        notes: list[str] = []
        if inp.clouds:  # each cloud topic to its configured source, as the live service reads them
            topics = sorted(t for t, info in reader.topics.items() if info.msgtype == POINTCLOUD2)
            if cloud_topic is not None and cloud_topic not in topics:
                topics = [cloud_topic]  # select_topics says what is wrong with it
            routes, notes = route_clouds(cfg, topics, chosen=cloud_topic)
            chosen: Any = list(routes)
        else:
            routes, chosen = {}, cloud_topic
        sel = select_topics(reader, cloud_topic=chosen, pose_topic=pose_topic, tf=tf,
                            default_frames=(inp.map_frame, inp.vehicle_frame))
        if not routes:
            routes = {sel.cloud_topic: sources_of(cfg)[0]}
        map_frame, vehicle_frame = inp.map_frame, inp.vehicle_frame
        pose_type = inp.pose_type
        tf_poser = None
        if sel.pose_topic is not None:
            first = _first_message(reader, sel.pose, sel.pose_type, sel.pose_topic)
            if first is None:
                raise BagError(f"{sel.pose_topic}: the pose topic has no messages")
            map_frame = strip_frame(first.header.frame_id) or map_frame
            if sel.pose_type == ODOMETRY:
                vehicle_frame = strip_frame(first.child_frame_id) or vehicle_frame
                pose_type = "Odometry"
            else:
                pose_type = "PoseStamped"
            notes.append(f"poses: {sel.pose_topic} ({sel.pose_type.rsplit('/', 1)[-1]}), "
                         f"{map_frame} -> {vehicle_frame}")
            tree = read_tf_tree(reader, sel.tf_static)
        else:
            tree = read_tf_tree(reader, sel.tf_static, sel.pose)
            map_frame, vehicle_frame = sel.tf_frames
            tf_poser = TfPoser(tree, map_frame, vehicle_frame)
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
        notes.insert(0, f"clouds: {sel.cloud_topic}" if not inp.clouds else
                     "clouds: " + ", ".join(f"{t} -> {r.name} ({r.kind})" for t, r in routes.items()))
        if statics:
            notes.append("static sensor frames: " + ", ".join(sorted(statics)))
        return OpenBag(reader, sel, routes, cfg.model_copy(update={"input": new_input}), tf_poser, statics, notes)
    except BaseException:
        reader.close()
        raise


def bag_span(reader: Any) -> tuple[int, float]:
    try:
        return int(reader.start_time), max(0.0, reader.duration / 1e9)
    except Exception:
        return 0, 0.0
