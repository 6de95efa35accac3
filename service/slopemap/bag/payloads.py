"""CDR payloads of a bag: decoded with a :class:`BagError` on failure, or their stamp read in place."""

from __future__ import annotations

import struct
from typing import Any

from slopemap.bag.errors import BagError, why
from slopemap.wire import cdr


def deserialize(raw: bytes, msgtype: str, topic: str) -> Any:
    try:
        return cdr.TYPESTORE.deserialize_cdr(raw, msgtype)
    except Exception as exc:
        raise BagError(f"{topic}: a {msgtype} message does not decode: {why(exc)}") from None


def cdr_stamp_ns(raw: bytes) -> int | None:
    """The ``header.stamp`` of a CDR message whose first field is a std_msgs/Header, read in place."""
    if len(raw) < 12 or raw[0] != 0 or raw[1] not in (0, 1):
        return None
    sec, nanosec = struct.unpack("<iI" if raw[1] == 1 else ">iI", raw[4:12])
    return sec * 1_000_000_000 + nanosec
