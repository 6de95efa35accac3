"""Opening a short-lived tool's Zenoh session, and saying why when it cannot be opened."""

from __future__ import annotations

import zenoh

from slopemap.cli.errors import EXIT_FAILURE, fail


def open_client_session(prog: str, conf: zenoh.Config) -> zenoh.Session | None:
    """A Zenoh session on ``conf``, or None after printing why it could not be opened (exit 1)."""
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        fail(prog, f"cannot open the Zenoh session: {exc}", EXIT_FAILURE)
        return None
