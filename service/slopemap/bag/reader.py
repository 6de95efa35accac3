"""Reading rosbag2 bags (.db3 or .mcap, no ROS install): the reader, the messages, the topics.

- :func:`open_bag` / :func:`messages`: a rosbags reader whose failures come out as :class:`BagError`;
  opening checks the chunk CRCs of an MCAP bag (:func:`check_chunks`) and refuses a damaged one;
- :func:`select_topics`: the cloud and pose sources, given or auto-detected;
- :func:`read_tf_tree`: the bag's static (and, when asked, moving) transforms as a :class:`TfTree`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from slopemap.bag.errors import BagError, why
from slopemap.bag.mcap_check import describe, scan
from slopemap.bag.tf import TF_MESSAGE, TF_STATIC_TOPIC, TF_TOPIC, TfTree, strip_frame
from slopemap.wire import cdr

POINTCLOUD2 = cdr.POINTCLOUD2
POSE_STAMPED = cdr.POSE_STAMPED
ODOMETRY = cdr.ODOMETRY
POSE_TYPES = (ODOMETRY, POSE_STAMPED)


def open_bag(path: str | Path) -> Any:
    """An open :class:`rosbags.rosbag2.Reader` of a rosbag2 folder, or of one ``.db3``/``.mcap`` file,
    whose MCAP chunks passed their CRC check (:func:`check_chunks`)."""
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
        raise BagError(f"{path}: cannot open as a rosbag2 bag: {why(exc)}") from None
    try:
        check_chunks(path, int(reader.start_time) if reader.message_count else 0)
    except BaseException:
        reader.close()
        raise
    return reader


def mcap_files(path: Path) -> list[Path]:
    """The MCAP storage files of a bag: ``path`` itself, or the ``.mcap`` files of its folder."""
    if path.is_dir():
        return sorted(p for p in path.iterdir() if p.suffix == ".mcap" and p.is_file())
    return [path] if path.suffix == ".mcap" else []


def check_chunks(path: Path, bag_start_ns: int) -> None:
    """Check the chunk CRCs of the bag's MCAP files (:mod:`slopemap.bag.mcap_check`): one read of
    each file. Raises :class:`BagError` naming the first damaged chunk and the messages it holds
    (topic, log time from ``bag_start_ns``). SQLite bags and chunks written with CRC 0 are not checked."""
    from rosbags.rosbag2.storage_mcap import DECOMPRESSORS

    def decompress(data: bytes, compression: str, size: int) -> bytes:
        return DECOMPRESSORS[compression](data, size)

    for file in mcap_files(path):
        try:
            with file.open("rb") as stream:
                found = scan(stream, decompress)
        except OSError as exc:
            raise BagError(f"{file}: cannot read: {exc.strerror or exc}") from None
        if found.damaged:
            raise BagError(f"{file}: {describe(found.damaged[0], bag_start_ns, len(found.damaged) - 1)}")
        if found.broken is not None:
            raise BagError(f"{file}: damaged or truncated: {found.broken}")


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
            raise BagError(f"{reader.path}: reading failed, the bag is damaged or truncated: {why(exc)}") from None
        yield item


@dataclasses.dataclass(frozen=True)
class Selection:
    """Where clouds and poses come from in a bag."""

    cloud: Any  # rosbags Connection(s) of the cloud topics: list
    cloud_topic: str  # the cloud topics, comma-separated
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


def select_topics(reader: Any, *, cloud_topic: str | Sequence[str] | None = None, pose_topic: str | None = None,
                  tf: Sequence[str] | None = None, default_frames: tuple[str, str] | None = None) -> Selection:
    """The cloud and pose sources.

    ``cloud_topic``: a topic or several; default: the one sensor_msgs/PointCloud2 topic. Poses: ``pose_topic``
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
        cloud_topics = [clouds[0]]
    else:
        cloud_topics = [cloud_topic] if isinstance(cloud_topic, str) else list(cloud_topic)
        for topic in cloud_topics:
            _check_type(reader, topic, (POINTCLOUD2,), "--cloud-topic")
    cloud_conns = [c for t in cloud_topics for c in _connections(reader, t)]
    cloud_topic = ", ".join(cloud_topics)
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
        return Selection(cloud_conns, cloud_topic, pose_topic, pose_type,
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
    return Selection(cloud_conns, cloud_topic, None, None, tf_conns, frames, tf_static)


def read_tf_tree(reader: Any, tf_static: Sequence[Any], tf: Sequence[Any] = ()) -> TfTree:
    """The frame tree of ``/tf_static`` (and the edges seen in ``/tf``): one pass over those topics."""
    tree = TfTree()
    for conn, _, raw in messages(reader, list(tf_static)):
        tree.add_tf_message(raw, conn.topic, static=True)
    for conn, _, raw in messages(reader, list(tf)):
        tree.add_tf_message(raw, conn.topic, static=False)
    return tree
