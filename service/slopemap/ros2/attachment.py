"""The attachment rmw_zenoh puts on every sample, and the GID of an entity.

Since rmw_zenoh_cpp 0.2.4 (Jazzy), 0.6.0 (Kilted) and in Rolling, the attachment is what
``zenoh::ext::Serializer`` writes for (int64 sequence number, int64 source timestamp, 16 bytes of
GID): 8 bytes little-endian, 8 bytes little-endian (ns since the UNIX epoch), the GID's length
(one byte, 16, a LEB128 varint) and the 16 bytes: 33 bytes in all.

An entity's GID is the XXH3-128 of its liveliness token, the low 64 bits then the high 64 bits,
each little-endian (rmw_zenoh's ``Entity`` constructor).
"""

from __future__ import annotations

import struct

import xxhash

GID_SIZE = 16
_LAYOUT = struct.Struct("<qqB16s")
SIZE = _LAYOUT.size


class AttachmentError(ValueError):
    """Bytes that are not an rmw_zenoh attachment."""


def encode(sequence_number: int, source_timestamp_ns: int, gid: bytes) -> bytes:
    """The attachment of one sample."""
    if len(gid) != GID_SIZE:
        raise ValueError(f"a GID is {GID_SIZE} bytes, got {len(gid)}")
    return _LAYOUT.pack(sequence_number, source_timestamp_ns, GID_SIZE, bytes(gid))


def decode(raw: bytes) -> tuple[int, int, bytes]:
    """``(sequence_number, source_timestamp_ns, gid)`` of an attachment."""
    if len(raw) != SIZE:
        raise AttachmentError(f"an rmw_zenoh attachment is {SIZE} bytes, got {len(raw)}")
    seq, stamp, length, gid = _LAYOUT.unpack(raw)
    if length != GID_SIZE:
        raise AttachmentError(f"the GID length byte is {length}, not {GID_SIZE}")
    return seq, stamp, gid


def entity_gid(token: str) -> bytes:
    """The GID rmw_zenoh derives from an entity's liveliness token."""
    return xxhash.xxh3_128_intdigest(token.encode("utf-8")).to_bytes(GID_SIZE, "little")
