"""rosbag2 helpers shared by ``slopemap replay`` and ``slopemap record`` (rosbags, no ROS install).

- :class:`BagError`: every problem with a bag (missing, not a bag, truncated, missing topics,
  unknown types) as one readable line; the commands print it and exit 2.
- :func:`open_bag` / :func:`messages`: a rosbags reader whose failures come out as :class:`BagError`.
- :class:`TfTree`: the static (``/tf_static``) and moving (``/tf``) transforms of a bag, the static
  chain from a sensor frame to the vehicle frame, and vehicle poses from a ``/tf`` edge chain.
- :func:`select_topics`: the cloud and pose sources, given or auto-detected.
- :class:`BagWriter`: a rosbag2 writer that adds a topic on its first message.
- :func:`write_drive_bag`: a bag of a simulated drive, to try ``replay`` without a vehicle.
"""

from __future__ import annotations

import dataclasses
import math
import struct
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from slopemap.core.pose import Pose, compose
from slopemap.wire import cdr

POINTCLOUD2 = cdr.POINTCLOUD2
POSE_STAMPED = cdr.POSE_STAMPED
ODOMETRY = cdr.ODOMETRY
OCCUPANCY_GRID = cdr.OCCUPANCY_GRID
GRID_MAP = cdr.GRID_MAP
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
POSE_TYPES = (ODOMETRY, POSE_STAMPED)
TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"
STORAGES = ("mcap", "sqlite3")

_T = cdr.TYPESTORE.types


class BagError(Exception):
    """A bag that cannot be used, with a one-line reason."""


# ---------------------------------------------------------------------------------------------
# Reading


def open_bag(path: str | Path) -> Any:
    """An open :class:`rosbags.rosbag2.Reader` of a rosbag2 folder, or of one ``.db3``/``.mcap`` file."""
    from rosbags.rosbag2 import Reader

    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such file or folder")
    if path.is_dir() and not (path / "metadata.yaml").exists():
        storage = sorted(p.name for p in path.iterdir() if p.suffix in (".db3", ".mcap"))
        hint = f" (it holds {storage[0]}: pass that file instead)" if storage else ""
        raise BagError(f"{path}: not a rosbag2 folder, no metadata.yaml{hint}")
    try:
        reader = Reader(path)
        reader.open()
    except Exception as exc:  # rosbags raises ReaderError, sqlite3 and yaml their own
        raise BagError(f"{path}: cannot open as a rosbag2 bag: {_why(exc)}") from None
    return reader


def messages(reader: Any, connections: Sequence[Any]) -> Iterator[tuple[Any, int, bytes]]:
    """``(connection, log time ns, raw CDR)`` of ``connections``; a storage failure (a truncated
    file, a corrupt chunk) raises :class:`BagError`."""
    if not connections:
        return
    it = iter(reader.messages(connections=connections))
    while True:
        try:
            item = next(it)
        except StopIteration:
            return
        except Exception as exc:
            raise BagError(f"{reader.path}: reading failed, the bag is damaged or truncated: {_why(exc)}") from None
        yield item


def _why(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


def deserialize(raw: bytes, msgtype: str, topic: str) -> Any:
    try:
        return cdr.TYPESTORE.deserialize_cdr(raw, msgtype)
    except Exception as exc:
        raise BagError(f"{topic}: a {msgtype} message does not decode: {_why(exc)}") from None


def cdr_stamp_ns(raw: bytes) -> int | None:
    """The ``header.stamp`` of a CDR message whose first field is a std_msgs/Header, read in place."""
    if len(raw) < 12 or raw[0] != 0 or raw[1] not in (0, 1):
        return None
    sec, nanosec = struct.unpack("<iI" if raw[1] == 1 else ">iI", raw[4:12])
    return sec * 1_000_000_000 + nanosec


# ---------------------------------------------------------------------------------------------
# Transforms


def _pose_of_transform(stamp_ns: int, t: Any) -> Pose:
    tr, q = t.translation, t.rotation
    quat = (float(q.x), float(q.y), float(q.z), float(q.w))
    norm = math.sqrt(sum(c * c for c in quat))
    if not (math.isfinite(norm) and norm > 0):
        raise BagError(f"a transform has a bad rotation {quat}")
    if abs(norm - 1.0) > 1e-9:  # leave rounding-level deviations alone, as the wire decoders do
        quat = tuple(c / norm for c in quat)  # type: ignore[assignment]
    return Pose(stamp_ns, (float(tr.x), float(tr.y), float(tr.z)), quat)  # type: ignore[arg-type]


def strip_frame(frame: str) -> str:
    return frame[1:] if frame.startswith("/") else frame  # tf2 frame ids have no leading slash


@dataclasses.dataclass
class TfTree:
    """The frame tree of a bag: child -> (parent, static transform or None for a moving edge)."""

    parents: dict[str, tuple[str, Pose | None]] = dataclasses.field(default_factory=dict)

    def add_tf_message(self, raw: bytes, topic: str, *, static: bool) -> list[tuple[str, str, Pose]]:
        """Add the transforms of one TFMessage; ``(parent, child, transform)`` of each."""
        msg = deserialize(raw, TF_MESSAGE, topic)
        out = []
        for ts in msg.transforms:
            parent, child = strip_frame(ts.header.frame_id), strip_frame(ts.child_frame_id)
            stamp = int(ts.header.stamp.sec) * 1_000_000_000 + int(ts.header.stamp.nanosec)
            pose = _pose_of_transform(stamp, ts.transform)
            if static or child not in self.parents or self.parents[child][1] is None:
                self.parents[child] = (parent, pose if static else None)
            out.append((parent, child, pose))
        return out

    def moving_edges(self) -> list[tuple[str, str]]:
        return sorted((p, c) for c, (p, t) in self.parents.items() if t is None)

    def chain(self, parent: str, child: str) -> list[tuple[str, str, Pose | None]] | None:
        """Edges ``(parent, child, static transform or None)`` from ``parent`` down to ``child``."""
        edges = []
        frame = child
        seen = {frame}
        while frame != parent:
            if frame not in self.parents:
                return None
            up, t = self.parents[frame]
            edges.append((up, frame, t))
            if up in seen:
                return None
            seen.add(up)
            frame = up
        return edges[::-1]

    def static_extrinsics(self, vehicle_frame: str, exclude: Iterable[str] = ()) -> dict[str, Pose]:
        """Each frame hanging below ``vehicle_frame`` by static transforms only -> its pose in it."""
        out = {}
        skip = set(exclude) | {vehicle_frame}
        for frame in self.parents:
            if frame in skip:
                continue
            edges = self.chain(vehicle_frame, frame)
            if edges and all(t is not None for _, _, t in edges):
                out[frame] = compose_chain([t for _, _, t in edges])  # type: ignore[misc]
        return out


def compose_chain(transforms: Sequence[Pose]) -> Pose:
    out = transforms[0]
    for t in transforms[1:]:
        out = compose(out, t)
    return out


class TfPoser:
    """Vehicle poses ``parent -> child`` from a ``/tf`` chain with exactly one moving edge
    (static edges above and below it are composed in)."""

    def __init__(self, tree: TfTree, parent: str, child: str) -> None:
        edges = tree.chain(parent, child)
        if edges is None:
            frames = ", ".join(f"{p}->{c}" for c, (p, _) in sorted(tree.parents.items())) or "none"
            raise BagError(f"no transform chain from {parent!r} to {child!r} in /tf and /tf_static "
                           f"(edges: {frames})")
        moving = [i for i, (_, _, t) in enumerate(edges) if t is None]
        if len(moving) != 1:
            what = "only static transforms" if not moving else \
                f"{len(moving)} moving transforms ({', '.join(f'{edges[i][0]}->{edges[i][1]}' for i in moving)})"
            raise BagError(f"the chain {parent!r} -> {child!r} has {what}; replay needs exactly one moving "
                           f"transform (pick it with --tf PARENT CHILD)")
        i = moving[0]
        self.parent, self.child = parent, child
        self.edge = (edges[i][0], edges[i][1])
        self.above = [t for _, _, t in edges[:i]]
        self.below = [t for _, _, t in edges[i + 1:]]

    def poses(self, transforms: Iterable[tuple[str, str, Pose]]) -> list[Pose]:
        """The vehicle poses carried by one TFMessage's transforms."""
        out = []
        for parent, child, t in transforms:
            if (parent, child) != self.edge:
                continue
            pose = compose_chain([*self.above, t, *self.below])
            out.append(dataclasses.replace(pose, stamp_ns=t.stamp_ns))
        return out


# ---------------------------------------------------------------------------------------------
# Topic selection


@dataclasses.dataclass(frozen=True)
class Selection:
    """Where clouds and poses come from in a bag."""

    cloud: Any  # rosbags Connection(s) of the cloud topic: list
    cloud_topic: str
    pose_topic: str | None  # a PoseStamped or Odometry topic, or None for /tf
    pose_type: str | None  # its message type
    pose: Any  # list of connections (the pose topic, or /tf)
    tf_frames: tuple[str, str] | None  # (parent, child) when poses come from /tf
    tf_static: Any  # list of /tf_static connections


def _connections(reader: Any, topic: str) -> list[Any]:
    return [c for c in reader.connections if c.topic == topic]


def _describe(reader: Any) -> str:
    topics = reader.topics
    return ", ".join(f"{t} ({info.msgtype})" for t, info in sorted(topics.items())) or "no topics"


def _check_type(reader: Any, topic: str, allowed: Sequence[str], option: str) -> str:
    conns = _connections(reader, topic)
    if not conns:
        raise BagError(f"{option} {topic}: no such topic in the bag; it has {_describe(reader)}")
    types = {c.msgtype for c in conns}
    if len(types) != 1 or next(iter(types)) not in allowed:
        raise BagError(f"{option} {topic}: type {', '.join(sorted(types))} is not "
                       f"{' or '.join(allowed)}")
    return next(iter(types))


def select_topics(reader: Any, *, cloud_topic: str | None = None, pose_topic: str | None = None,
                  tf: Sequence[str] | None = None, default_frames: tuple[str, str] | None = None) -> Selection:
    """The cloud and pose sources.

    ``cloud_topic`` default: the one sensor_msgs/PointCloud2 topic. Poses: ``pose_topic``
    (PoseStamped or Odometry), or ``tf = (parent, child)`` from /tf; neither: the one
    Odometry/PoseStamped topic, else /tf between ``default_frames`` if that chain exists, else the
    one moving edge in /tf. Raises :class:`BagError` naming what is missing or ambiguous.
    """
    topics = reader.topics
    if cloud_topic is None:
        clouds = sorted(t for t, info in topics.items() if info.msgtype == POINTCLOUD2)
        if len(clouds) != 1:
            what = "no sensor_msgs/msg/PointCloud2 topic" if not clouds else \
                f"{len(clouds)} PointCloud2 topics ({', '.join(clouds)}); choose one with --cloud-topic"
            raise BagError(f"{reader.path}: {what}; it has {_describe(reader)}")
        cloud_topic = clouds[0]
    else:
        _check_type(reader, cloud_topic, (POINTCLOUD2,), "--cloud-topic")
    tf_static = _connections(reader, TF_STATIC_TOPIC)
    if pose_topic is not None and tf is not None:
        raise BagError("--pose-topic and --tf are exclusive: poses come from one source")
    if pose_topic is None and tf is None:
        candidates = sorted(t for t, info in topics.items() if info.msgtype in POSE_TYPES)
        if len(candidates) == 1:
            pose_topic = candidates[0]
        elif len(candidates) > 1:
            raise BagError(f"{reader.path}: {len(candidates)} pose topics ({', '.join(candidates)}); "
                           f"choose one with --pose-topic or use --tf PARENT CHILD")
        elif not _connections(reader, TF_TOPIC):
            raise BagError(f"{reader.path}: no pose source: no nav_msgs/msg/Odometry or "
                           f"geometry_msgs/msg/PoseStamped topic and no /tf; it has {_describe(reader)}")
    if pose_topic is not None:
        pose_type = _check_type(reader, pose_topic, POSE_TYPES, "--pose-topic")
        return Selection(_connections(reader, cloud_topic), cloud_topic, pose_topic, pose_type,
                         _connections(reader, pose_topic), None, tf_static)
    tf_conns = _connections(reader, TF_TOPIC)
    if not tf_conns:
        raise BagError(f"--tf: the bag has no /tf topic; it has {_describe(reader)}")
    for c in tf_conns + tf_static:
        if c.msgtype != TF_MESSAGE:
            raise BagError(f"{c.topic}: type {c.msgtype} is not {TF_MESSAGE}")
    frames = None if tf is None else (strip_frame(tf[0]), strip_frame(tf[1]))
    if frames is None:
        tree = read_tf_tree(reader, tf_static, tf_conns)
        if default_frames is not None and tree.chain(*default_frames) is not None:
            frames = default_frames
        else:
            edges = tree.moving_edges()
            if len(edges) != 1:
                listed = ", ".join(f"{p} {c}" for p, c in edges) or "none"
                raise BagError(f"{reader.path}: cannot tell the vehicle pose in /tf: {len(edges)} moving "
                               f"transforms ({listed}); choose one with --tf PARENT CHILD")
            frames = edges[0]
    return Selection(_connections(reader, cloud_topic), cloud_topic, None, None, tf_conns, frames, tf_static)


def read_tf_tree(reader: Any, tf_static: Sequence[Any], tf: Sequence[Any] = ()) -> TfTree:
    """The frame tree of ``/tf_static`` (and the edges seen in ``/tf``): one pass over those topics."""
    tree = TfTree()
    for conn, _, raw in messages(reader, list(tf_static)):
        tree.add_tf_message(raw, conn.topic, static=True)
    for conn, _, raw in messages(reader, list(tf)):
        tree.add_tf_message(raw, conn.topic, static=False)
    return tree


# ---------------------------------------------------------------------------------------------
# Writing


def storage_plugin(name: str) -> Any:
    from rosbags.rosbag2 import StoragePlugin

    try:
        return {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}[name]
    except KeyError:
        raise BagError(f"storage must be one of {', '.join(STORAGES)}, got {name!r}") from None


class BagWriter:
    """A rosbag2 bag being written; a topic is added on its first message (one type per topic)."""

    def __init__(self, path: str | Path, storage: str = "mcap") -> None:
        from rosbags.rosbag2 import Writer

        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path} exists already; rosbag2 bags are never overwritten")
        plugin = storage_plugin(storage)
        try:
            self._writer = Writer(self.path, version=Writer.VERSION_LATEST, storage_plugin=plugin)
            self._writer.open()
        except Exception as exc:
            raise BagError(f"{self.path}: cannot create the bag: {_why(exc)}") from None
        self._connections: dict[str, Any] = {}
        self.types: dict[str, str] = {}
        self.counts: dict[str, int] = {}

    def write(self, topic: str, msgtype: str, stamp_ns: int, raw: bytes) -> None:
        conn = self._connections.get(topic)
        if conn is None:
            conn = self._writer.add_connection(topic, msgtype, typestore=cdr.TYPESTORE)
            self._connections[topic] = conn
            self.types[topic] = msgtype
            self.counts[topic] = 0
        elif self.types[topic] != msgtype:
            raise ValueError(f"{topic} holds {self.types[topic]}, not {msgtype}")
        self._writer.write(conn, int(stamp_ns), raw)
        self.counts[topic] += 1

    def close(self) -> None:
        self._writer.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def tf_message_cdr(transforms: Sequence[tuple[str, str, Pose]]) -> bytes:
    """tf2_msgs/TFMessage of ``(parent, child, transform)`` items (each stamped with its pose's stamp)."""
    items = []
    for parent, child, t in transforms:
        sec, nanosec = divmod(int(t.stamp_ns), 1_000_000_000)
        items.append(_T["geometry_msgs/msg/TransformStamped"](
            header=_T["std_msgs/msg/Header"](stamp=_T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec),
                                             frame_id=parent),
            child_frame_id=child,
            transform=_T["geometry_msgs/msg/Transform"](
                translation=_T["geometry_msgs/msg/Vector3"](x=float(t.position[0]), y=float(t.position[1]),
                                                            z=float(t.position[2])),
                rotation=_T["geometry_msgs/msg/Quaternion"](x=float(t.orientation[0]), y=float(t.orientation[1]),
                                                            z=float(t.orientation[2]), w=float(t.orientation[3])))))
    return cdr.serialize(_T[TF_MESSAGE](transforms=items), TF_MESSAGE)


def write_drive_bag(path: str | Path, frames: Iterable[Any], *, storage: str = "mcap", pose_source: str = "odometry",
                    cloud_frame: str = "base_link", sensor: Pose | None = None, map_frame: str = "odom",
                    vehicle_frame: str = "base_link", cloud_topic: str = "/points_ground",
                    pose_topic: str = "/odom", pose_rate_div: int = 1, cloud_latency_s: float = 0.0) -> dict[str, int]:
    """Write simulated frames (:class:`slopemap.sim.Frame`: map-frame clouds, reported poses) as a bag.

    Args:
        frames: the drive's frames.
        pose_source: ``"odometry"`` (nav_msgs/Odometry on ``pose_topic``), ``"pose"``
            (geometry_msgs/PoseStamped on ``pose_topic``) or ``"tf"`` (``map_frame -> vehicle_frame``
            on /tf).
        cloud_frame: ``map_frame``, ``vehicle_frame`` or a sensor frame; a sensor frame needs
            ``sensor`` (its pose in the vehicle frame), written once to /tf_static.
        pose_rate_div: write a pose for every n-th frame only (>= 1), to test interpolation gaps.
        cloud_latency_s: log each cloud this long after its stamp (a driver publishes a scan
            after it ends); 0: 1 ns after its pose.

    Each frame's pose is logged at the frame's stamp, its cloud after it. Returns the message
    count per topic.
    """
    from slopemap.sim.lidar import to_frame

    if pose_source not in ("odometry", "pose", "tf"):
        raise ValueError(f"pose_source must be 'odometry', 'pose' or 'tf', got {pose_source!r}")
    if cloud_frame not in (map_frame, vehicle_frame) and sensor is None:
        raise ValueError(f"cloud_frame {cloud_frame!r} is a sensor frame: give its pose as sensor=")
    with BagWriter(path, storage) as bag:
        first = True
        for k, frame in enumerate(frames):
            stamp = int(frame.stamp_ns)
            if first and sensor is not None:
                bag.write(TF_STATIC_TOPIC, TF_MESSAGE, stamp,
                          tf_message_cdr([(vehicle_frame, cloud_frame, dataclasses.replace(sensor, stamp_ns=stamp))]))
            first = False
            if k % max(1, pose_rate_div) == 0:
                pose = frame.pose
                if pose_source == "odometry":
                    bag.write(pose_topic, ODOMETRY, stamp, cdr.encode_odometry_cdr(pose, map_frame, vehicle_frame))
                elif pose_source == "pose":
                    bag.write(pose_topic, POSE_STAMPED, stamp, cdr.encode_pose_cdr(pose, map_frame))
                else:
                    bag.write(TF_TOPIC, TF_MESSAGE, stamp, tf_message_cdr([(map_frame, vehicle_frame, pose)]))
            xyz = np.asarray(frame.xyz)
            if cloud_frame == vehicle_frame:
                xyz = to_frame(xyz, frame.pose)
            elif cloud_frame != map_frame:
                xyz = to_frame(xyz, compose(frame.pose, sensor))  # type: ignore[arg-type]
            bag.write(cloud_topic, POINTCLOUD2, stamp + max(1, int(round(cloud_latency_s * 1e9))),
                      cdr.encode_cloud_cdr(np.asarray(xyz, dtype=np.float32), frame.roughness, stamp, cloud_frame))
        return dict(bag.counts)
