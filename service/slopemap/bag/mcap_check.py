"""The chunk CRCs of an MCAP file checked, and the damaged chunks named (topics, log times).

An MCAP chunk record holds its messages and the CRC32 of their uncompressed bytes; the message
index records after it list each message's channel and log time, so a damaged chunk can be said
as the messages it holds. A CRC of 0 means "not written" (the MCAP format's word for it): such a
chunk is counted as unchecked, not as damaged.

Functional core: :func:`scan` reads a binary stream and returns what it found; nothing is raised
for a damaged file (only for a stream that cannot be read). The record layout is the MCAP
specification's (opcode u8, length u64, body; little-endian).
"""

from __future__ import annotations

import dataclasses
import struct
from binascii import crc32
from collections.abc import Callable
from typing import BinaryIO

MAGIC = b"\x89MCAP0\r\n"
OP_CHANNEL = 0x04
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_FOOTER = 0x02
#: opcode + length
RECORD_HEAD_BYTES = 9
#: where a chunk record's CRC is, from the record's start: after its head and three u64, bytes
CHUNK_CRC_AT_BYTES = RECORD_HEAD_BYTES + 24
#: a chunk body's fixed head: message start and end time, uncompressed size (u64 each), CRC (u32)
_CHUNK_HEAD = struct.Struct("<QQQI")


@dataclasses.dataclass(frozen=True)
class ChunkDamage:
    """One chunk whose bytes are not the ones written.

    Attributes:
        number: the chunk's place in the file, from 1; ``of``: the file's chunk count.
        offset_bytes, length_bytes: where the chunk record is in the file, bytes.
        problem: what is wrong (``"CRC mismatch"``, ``"does not decompress: ..."``).
        messages: ``(topic, log time ns)`` of each message the chunk holds, in log-time order, from
            the message index after it (empty when that index is gone too).
        start_ns, end_ns: the chunk's message log-time span as its head says, ns.
    """

    number: int
    of: int
    offset_bytes: int
    length_bytes: int
    problem: str
    messages: tuple[tuple[str, int], ...]
    start_ns: int
    end_ns: int


@dataclasses.dataclass(frozen=True)
class Scan:
    """What :func:`scan` found: chunk counts, the damaged chunks, and a framing problem if the
    records could not be followed to the end (``broken``: a one-line reason, or None)."""

    chunks: int
    unchecked: int  # chunks with CRC 0 (none written)
    damaged: tuple[ChunkDamage, ...]
    broken: str | None


Decompress = Callable[[bytes, str, int], bytes]


def _plain(data: bytes, compression: str, size: int) -> bytes:
    if compression:
        raise ValueError(f"no decompressor for {compression!r}")
    return data


def scan(stream: BinaryIO, decompress: Decompress = _plain) -> Scan:
    """Follow every record of the MCAP file ``stream`` and check each chunk's CRC.

    ``decompress(data, compression, uncompressed size)`` undoes a chunk's compression
    (``""``: none).
    """
    if stream.read(len(MAGIC)) != MAGIC:
        return Scan(0, 0, (), "not an MCAP file (no MCAP magic at its start)")
    topics: dict[int, str] = {}
    chunks: list[tuple[int, int, str | None, int, int]] = []  # offset, length, problem, start, end
    index: dict[int, list[tuple[int, int]]] = {}  # chunk number -> (channel id, log time) of its messages
    unchecked = 0
    broken = None
    end_bytes = stream.seek(0, 2)
    offset = stream.seek(len(MAGIC))
    while offset < end_bytes:
        head = stream.read(RECORD_HEAD_BYTES)
        if len(head) < RECORD_HEAD_BYTES:
            broken = f"the record at byte {offset} is cut short"
            break
        opcode, length = struct.unpack("<BQ", head)
        if offset + RECORD_HEAD_BYTES + length > end_bytes:
            broken = f"the record at byte {offset} (opcode 0x{opcode:02x}) claims {length} bytes past the file's end"
            break
        if opcode == OP_CHUNK:
            body = stream.read(length)
            problem, start_ns, end_ns, crc_written = _check_chunk(body, decompress)
            unchecked += crc_written == 0
            chunks.append((offset, RECORD_HEAD_BYTES + length, problem, start_ns, end_ns))
        elif opcode == OP_MESSAGE_INDEX and chunks:
            _read_message_index(stream.read(length), index.setdefault(len(chunks), []))
        elif opcode == OP_CHANNEL:
            body = stream.read(length)
            if len(body) >= 8:
                (channel_id,) = struct.unpack_from("<H", body, 0)
                (topic_len,) = struct.unpack_from("<I", body, 4)
                topics.setdefault(channel_id, body[8:8 + topic_len].decode("utf-8", "replace"))
        elif opcode == OP_FOOTER:
            break
        else:
            stream.seek(length, 1)
        offset += RECORD_HEAD_BYTES + length
    damaged = tuple(
        ChunkDamage(number, len(chunks), off, length, problem,
                    tuple((topics.get(cid, f"channel {cid}"), t) for cid, t in sorted(index.get(number, []),
                                                                                   key=lambda m: m[1])),
                    start_ns, end_ns)
        for number, (off, length, problem, start_ns, end_ns) in enumerate(chunks, start=1) if problem is not None)
    return Scan(len(chunks), unchecked, damaged, broken)


def _check_chunk(body: bytes, decompress: Decompress) -> tuple[str | None, int, int, int]:
    """``(problem or None, start ns, end ns, CRC written)`` of one chunk record's body."""
    if len(body) < _CHUNK_HEAD.size + 4:
        return "its head is cut short", 0, 0, 0
    start_ns, end_ns, size, crc = _CHUNK_HEAD.unpack_from(body, 0)
    at = _CHUNK_HEAD.size
    (name_len,) = struct.unpack_from("<I", body, at)
    at += 4
    compression = body[at:at + name_len].decode("utf-8", "replace")
    at += name_len
    if at + 8 > len(body):
        return "its head is cut short", start_ns, end_ns, crc
    (records_len,) = struct.unpack_from("<Q", body, at)
    at += 8
    if crc == 0:
        return None, start_ns, end_ns, crc
    try:
        raw = decompress(bytes(body[at:at + records_len]), compression, size)
    except Exception as exc:  # each decompressor raises its own
        return f"does not decompress ({type(exc).__name__})", start_ns, end_ns, crc
    if crc32(raw) != crc:
        return "CRC mismatch", start_ns, end_ns, crc
    return None, start_ns, end_ns, crc


def _read_message_index(body: bytes, into: list[tuple[int, int]]) -> None:
    """Append ``(channel id, log time ns)`` of each entry of one message index record."""
    if len(body) < 6:
        return
    channel_id, records_len = struct.unpack_from("<HI", body, 0)
    records = body[6:6 + records_len]
    into.extend((channel_id, t) for t, _ in struct.iter_unpack("<QQ", records[:len(records) // 16 * 16]))


def describe(damage: ChunkDamage, bag_start_ns: int, more: int = 0) -> str:
    """One line naming a damaged chunk: its place, bytes, problem and the messages it holds (topic,
    log time in s from ``bag_start_ns``, and in ns); ``more`` other damaged chunks are counted."""
    d = damage
    where = (f"chunk {d.number} of {d.of} (bytes {d.offset_bytes}-{d.offset_bytes + d.length_bytes - 1}) "
             f"is damaged ({d.problem})")
    msgs = d.messages

    def at(t_ns: int) -> str:
        return f"{(t_ns - bag_start_ns) / 1e9:.3f} s (log time {t_ns} ns)"

    if not msgs:
        held = f"its messages logged {at(d.start_ns)} to {at(d.end_ns)}"
    elif len(msgs) <= 3:
        held = "it holds " + ", ".join(f"{topic} at {at(t)}" for topic, t in msgs)
    else:
        counts: dict[str, int] = {}
        for topic, _ in msgs:
            counts[topic] = counts.get(topic, 0) + 1
        held = (f"it holds {len(msgs)} messages (" + ", ".join(f"{topic} {n}" for topic, n in counts.items())
                + f") logged {at(msgs[0][1])} to {at(msgs[-1][1])}")
    tail = f"; {more} more chunk{'' if more == 1 else 's'} damaged" if more else ""
    return f"{where}: {held}{tail}"
