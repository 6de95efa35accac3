"""One ``get`` of the service's ``latest`` queryable, with the reason when it fails."""

from __future__ import annotations

from collections.abc import Sequence

import msgpack
import zenoh

from slopemap import wire
from slopemap.client.map import ClientError, SlopeMap


def latest_reply(session: zenoh.Session, key: str, *, layers: Sequence[str] | None = None,
                 timeout_s: float = 5.0) -> tuple[bytes, dict]:
    """``(GridMap msgpack payload, attachment dict)`` of one ``latest`` query, as received.

    Raises :class:`ClientError` (``no_reply`` or ``refused``) as :func:`latest` does.
    """
    params = "format=msgpack" + (f";layers={','.join(layers)}" if layers else "")
    try:
        replies = list(session.get(f"{key}?{params}", timeout=timeout_s))
    except zenoh.ZError as exc:
        raise ClientError("no_reply", f"the query on {key} failed: {exc}") from None
    for reply in replies:
        if reply.ok is None:
            raise ClientError("refused", f"the service refused: {reply.err.payload.to_string()}")
        meta: dict = {}
        if reply.ok.attachment is not None:
            try:
                unpacked = msgpack.unpackb(reply.ok.attachment.to_bytes())
            except (ValueError, msgpack.UnpackException):
                unpacked = None
            meta = unpacked if isinstance(unpacked, dict) else {}
        return reply.ok.payload.to_bytes(), meta
    raise ClientError("no_reply", f"no reply on {key} within {timeout_s:g} s")


def latest(session: zenoh.Session, key: str, *, layers: Sequence[str] | None = None,
           timeout_s: float = 5.0, heading_bins: int | None = None) -> SlopeMap:
    """The service's latest map.

    Parameters
    ----------
    session : zenoh.Session
        An open session that reaches the service.
    key : str
        The service's ``latest`` key, e.g. ``robot/slope_map/latest`` (``keys.latest``).
    layers : sequence of str, optional
        Layers to fetch (default: every layer the map has).
    timeout_s : float
        How long to wait for the reply, s.
    heading_bins : int, optional
        N of ``headings_blocked``, when the reply does not say it (the service says it).

    Raises
    ------
    ClientError
        ``no_reply`` (nothing within ``timeout_s``), ``refused`` (the service's reason, e.g. no map
        yet or an unknown layer) or ``bad_reply`` (a reply that does not decode).
    """
    payload, meta = latest_reply(session, key, layers=layers, timeout_s=timeout_s)
    try:
        gridmap = wire.decode_gridmap(payload)
    except wire.WireError as exc:
        raise ClientError("bad_reply", f"bad reply on {key}: {exc}") from None
    return SlopeMap.from_gridmap(gridmap, heading_bins=meta.get("heading_bins", heading_bins))
