"""Every way this project builds a Zenoh session config, in one place.

- :func:`build_zenoh_config`: the service's, from the ``zenoh`` config section;
- :func:`zenoh_error_text`: a Zenoh error as a user reads it, without the Rust source locations;
- :func:`client_section`: that section made safe for a short-lived tool (health, snapshot, record);
- :func:`endpoints_config`: a session that reaches only the endpoints it is given, multicast
  scouting off (the demo's vehicle, benchmarks and tests on loopback);
- :func:`free_loopback_port`, :func:`loopback_endpoint`: a ``tcp/127.0.0.1:<port>`` to listen on.
"""

from __future__ import annotations

import json
import re
import socket

import zenoh

from slopemap.config.schema import ZenohSection


def build_zenoh_config(section: ZenohSection) -> zenoh.Config:
    """The user's zenoh JSON5 file (or Zenoh's defaults), with ``mode``, ``connect``,
    ``listen`` and ``overrides`` applied on top. Raises ``ValueError`` naming the bad item."""
    if section.config_file:
        try:
            conf = zenoh.Config.from_file(section.config_file)
        except Exception as exc:  # zenoh raises its own error type for unreadable files
            raise ValueError(f"zenoh.config_file {section.config_file}: {zenoh_error_text(exc)}") from None
    else:
        conf = zenoh.Config()
    items: list[tuple[str, object]] = []
    if section.mode is not None:
        items.append(("mode", section.mode))
    if section.connect:
        items.append(("connect/endpoints", list(section.connect)))
    if section.listen:
        items.append(("listen/endpoints", list(section.listen)))
    items.extend(section.overrides.items())
    for key, value in items:
        try:
            conf.insert_json5(key, json.dumps(value))
        except Exception as exc:
            name = "zenoh." + (key if key in ("mode",) else key.split("/")[0] if "/endpoints" in key
                               else f"overrides.{key}")
            raise ValueError(f"{name}: zenoh rejected {value!r}: {zenoh_error_text(exc)}") from None
    return conf


# Zenoh's errors end every cause with where the Rust code raised it, " at /root/.cargo/git/
# checkouts/zenoh-<hash>/<rev>/io/zenoh-link-commons/src/tcp.rs:61." (one per nested cause), which
# says nothing to a user. A location is " at " and a path (POSIX, Windows or relative) of a ``.rs``
# file, then ``:line[:column]`` and the period zenoh appends; an endpoint (``tcp/127.0.0.1:7447``)
# or a user's file and line (``/etc/zenoh.json5:3``) is not Rust source, so it stays.
_SOURCE_LOCATION = re.compile(r"""(?:^|\s+)at\s+[^\s"'\])]+\.rs:\d+(?::\d+)?\.?""")
# serde's Debug form of a JSON5 error, which zenoh passes on as is.
_QUOTED = r'"((?:[^"\\]|\\.)*)"'
_SERDE_MESSAGE = re.compile(
    r"Message \{ msg: " + _QUOTED + r", location: (?:Some\(Location \{ line: (\d+), column: (\d+) \}\)|None) \}")
# insert_json5's errors: the location is in the one inserted value, always its line 1, column 1.
_JSON5_ERR = re.compile(r"Json5Err\(" + _SERDE_MESSAGE.pattern + r"\)")
_DEBUG_STR = re.compile(r"Str\(" + _QUOTED + r"\)")
# A JSON5 syntax error of a config file, as pest draws it over several lines.
_PEST = re.compile(r"^\s*-->\s*(\d+):(\d+)\s*\n.*\n\s*=\s*(.+?)\s*$", re.S)


def _unescape(text: str) -> str:
    return re.sub(r"\\(.)", lambda m: {"n": "\n", "t": "\t"}.get(m.group(1), m.group(1)), text)


def zenoh_error_text(exc: BaseException | str) -> str:
    """A Zenoh error (or its text) on one line, as a user reads it: without the Rust source
    locations zenoh appends to every cause, and with serde's and pest's error wrappers reduced to
    their message and, for a config file, its line and column."""
    text = _SOURCE_LOCATION.sub("", str(exc))
    text = _JSON5_ERR.sub(lambda m: _unescape(m.group(1)), text)
    text = _SERDE_MESSAGE.sub(
        lambda m: _unescape(m.group(1)) + (f" (line {m.group(2)}, column {m.group(3)})" if m.group(2) else ""), text)
    text = _DEBUG_STR.sub(lambda m: _unescape(m.group(1)), text)
    pest = _PEST.match(text)
    if pest:
        text = f"{pest.group(3)} (line {pest.group(1)}, column {pest.group(2)})"
    return " ".join(text.split())


def endpoints_config(*, mode: str = "peer", connect: list[str] | tuple[str, ...] = (),
                     listen: list[str] | tuple[str, ...] = ()) -> zenoh.Config:
    """A session that connects to ``connect`` and listens on ``listen`` only: no multicast scouting,
    so two such sessions meet the same way on any machine with a loopback."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    return conf


def client_section(section: ZenohSection) -> ZenohSection:
    """The zenoh section for a short-lived tool (health, snapshot) reading a service's config:
    never listen on the service's endpoints, never be a router."""
    mode = "peer" if section.mode == "router" else section.mode
    return section.model_copy(update={"listen": [], "mode": mode})


def free_loopback_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now (for local tools and tests)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def loopback_endpoint(port: int) -> str:
    """The Zenoh endpoint ``tcp/127.0.0.1:<port>``."""
    return f"tcp/127.0.0.1:{port}"
