"""Writing rosbag2 bags: a writer that adds a topic on its first message, and TFMessage payloads."""

from __future__ import annotations

import functools
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from slopemap.bag.errors import BagError, why
from slopemap.bag.tf import TF_MESSAGE
from slopemap.core.pose import Pose
from slopemap.wire import cdr

STORAGES = ("mcap", "sqlite3")

_T = cdr.TYPESTORE.types


@functools.cache
def _crc_writer() -> Any:
    """rosbags' Writer whose MCAP storage writes each chunk's CRC32 (rosbags writes 0, "none"), so a
    damaged chunk is told on reading (:mod:`slopemap.bag.mcap_check`) instead of mapped."""
    from binascii import crc32

    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.storage_mcap import McapWriter

    from slopemap.bag.mcap_check import CHUNK_CRC_AT_BYTES

    class CrcMcapWriter(McapWriter):  # type: ignore[misc]
        def close_chunk(self) -> None:
            crc = crc32(self.chunk.bio.getbuffer())  # of the chunk's uncompressed records, as MCAP asks
            chunk_at = self.bio.tell()
            super().close_chunk()
            end = self.bio.tell()
            self.bio.seek(chunk_at + CHUNK_CRC_AT_BYTES)
            self.bio.write(crc.to_bytes(4, "little"))
            self.bio.seek(end)

    class CrcWriter(Writer):  # type: ignore[misc]
        STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: CrcMcapWriter}

    return CrcWriter


def storage_plugin(name: str) -> Any:
    from rosbags.rosbag2 import StoragePlugin

    try:
        return {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}[name]
    except KeyError:
        raise BagError(f"storage must be one of {', '.join(STORAGES)}, got {name!r}") from None


class BagWriter:
    """A rosbag2 bag being written; a topic is added on its first message (one type per topic).
    MCAP chunks carry their CRC32, checked when the bag is opened (:func:`slopemap.bag.open_bag`)."""

    def __init__(self, path: str | Path, storage: str = "mcap") -> None:
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path} exists already; rosbag2 bags are never overwritten")
        plugin = storage_plugin(storage)
        try:
            writer_type = _crc_writer()
            self._writer = writer_type(self.path, version=writer_type.VERSION_LATEST, storage_plugin=plugin)
            self._writer.open()
        except Exception as exc:
            raise BagError(f"{self.path}: cannot create the bag: {why(exc)}") from None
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
