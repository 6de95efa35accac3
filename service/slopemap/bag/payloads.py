"""CDR payloads of a bag: decoded with a :class:`BagError` on failure, or their stamp read in place."""

from __future__ import annotations

from typing import Any

from slopemap.bag.errors import BagError, why
from slopemap.wire import cdr
from slopemap.wire.cdr import cdr_stamp_ns  # noqa: F401  (re-exported: the bag API reads stamps)


def deserialize(raw: bytes, msgtype: str, topic: str) -> Any:
    try:
        return cdr.TYPESTORE.deserialize_cdr(raw, msgtype)
    except Exception as exc:
        raise BagError(f"{topic}: a {msgtype} message does not decode: {why(exc)}") from None
