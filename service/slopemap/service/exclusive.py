"""One service per namespace: at start, before it subscribes to anything, a service looks for
another's liveliness token on its ``keys.alive``. Two services on one namespace would both fuse the
same clouds and publish on the same keys, and a bare ``serve`` with Zenoh's defaults (peer mode,
multicast scouting, namespace ``robot``) would join another host's vehicle."""

from __future__ import annotations

import zenoh

#: how long to wait for the replies of the services already known to the session, s
LOOK_TIMEOUT_S = 1.0


class NamespaceTaken(RuntimeError):
    """Another service holds the namespace; ``zid`` is its Zenoh id ("unknown" when it did not say)."""

    def __init__(self, alive_key: str, zid: str) -> None:
        super().__init__(f"another slopemap service (zenoh id {zid}) already runs on this namespace: its token "
                         f"{alive_key} is up. Pick another namespace (--ns, keys.ns), turn multicast scouting "
                         "off if that service is on another host, or share it deliberately (--share-namespace)")
        self.alive_key = alive_key
        self.zid = zid


def holder(session: zenoh.Session, alive_key: str, latest_key: str, timeout_s: float = LOOK_TIMEOUT_S) -> str | None:
    """The Zenoh id of the service whose token is up on ``alive_key`` ("unknown" when its ``latest``
    queryable does not answer), or None when there is none. A liveliness reply carries no replier,
    so the id is the replier of a ``latest`` query, which every service answers (an error reply
    before its first map)."""
    if not any(r.ok is not None for r in session.liveliness().get(alive_key, timeout=timeout_s)):
        return None
    for reply in session.get(f"{latest_key}?layers=cost", timeout=timeout_s):
        if reply.replier_id is not None:
            return str(reply.replier_id.zid)
    return "unknown"


def claim(session: zenoh.Session, alive_key: str, latest_key: str, *, exclusive: bool) -> str | None:
    """Raise :class:`NamespaceTaken` when ``exclusive`` and another service holds the namespace;
    returns the other's Zenoh id when it is shared deliberately (None when there is none)."""
    other = holder(session, alive_key, latest_key)
    if other is not None and exclusive:
        raise NamespaceTaken(alive_key, other)
    return other
