"""Opening a short-lived tool's Zenoh session, and saying why when it cannot be opened."""

from __future__ import annotations

import errno
import re

import zenoh

from slopemap.cli.errors import EXIT_FAILURE, EXIT_USAGE, ToolExit, fail
from slopemap.service.session import zenoh_error_text

# Zenoh raises one error type, ZError, whose text alone tells why a session did not open. Failures
# of the world at run time carry the operating system's socket error ("Address already in use (os
# error 98)") or are zenoh giving up on its peers ("Unable to connect to any of [...]", a name that
# does not resolve now); a restart may cure them. Everything else zenoh.open raises is zenoh
# refusing a value of the configuration ("invalid port value", "Unicast not supported for foo
# protocol", "Missing TLS private key", "No peer specified and multicast scouting deactivated!"),
# which only an edit cures. Errno values are the platform's, so they are matched by name.
_RUNTIME_ERRNOS = frozenset(getattr(errno, name) for name in (
    "EADDRINUSE", "EADDRNOTAVAIL", "ECONNREFUSED", "ECONNRESET", "ECONNABORTED", "ENETDOWN", "ENETUNREACH",
    "EHOSTDOWN", "EHOSTUNREACH", "ETIMEDOUT") if hasattr(errno, name))
_OS_ERROR = re.compile(r"\(os error (\d+)\)")
_RUNTIME_TEXTS = re.compile(r"unable to connect|failed to lookup address|timed out|timeout", re.I)


def open_failure_code(exc: BaseException | str) -> int:
    """The exit code of a Zenoh session that did not open: EXIT_FAILURE (1) for a failure at run
    time (a port in use, a router unreachable), EXIT_USAGE (2) for zenoh refusing the configuration."""
    text = str(exc)
    if any(int(code) in _RUNTIME_ERRNOS for code in _OS_ERROR.findall(text)) or _RUNTIME_TEXTS.search(text):
        return EXIT_FAILURE
    return EXIT_USAGE


def open_client_session(prog: str, conf: zenoh.Config) -> zenoh.Session:
    """A Zenoh session on ``conf``; when it cannot be opened, print why and raise :class:`ToolExit`
    with :func:`open_failure_code` (2 when zenoh refuses the configuration, 1 otherwise)."""
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        text = zenoh_error_text(exc)
        raise ToolExit(fail(prog, f"cannot open the Zenoh session: {text}", open_failure_code(text))) from None
