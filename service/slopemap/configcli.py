"""`slopemap config`: print the effective configuration and where each value came from.

Also home of the flags shared by every command that builds a :class:`ServiceConfig`
(``serve``, ``config``): ``--config``, ``--zenoh-config``, ``--mode``, ``--connect``,
``--listen``, ``--ns`` and the general ``--set KEY=VALUE``.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from slopemap import config as C


def add_config_flags(parser: argparse.ArgumentParser) -> None:
    """The configuration flags; read them back with :func:`load_from_args`."""
    g = parser.add_argument_group("configuration (file, then SLOPEMAP_* environment, then these flags)")
    g.add_argument("--config", metavar="FILE", help="TOML configuration file (default: $SLOPEMAP_CONFIG)")
    g.add_argument("--zenoh-config", metavar="FILE", help="zenoh JSON5 config file (zenoh.config_file)")
    g.add_argument("--mode", choices=("peer", "client", "router"), help="zenoh mode (zenoh.mode)")
    g.add_argument("--connect", metavar="EP", action="append",
                   help="zenoh endpoint to connect to, e.g. tcp/10.0.0.1:7447; repeatable (zenoh.connect)")
    g.add_argument("--listen", metavar="EP", action="append",
                   help="zenoh endpoint to listen on; repeatable (zenoh.listen)")
    g.add_argument("--ns", metavar="NS", help="key namespace (keys.ns)")
    g.add_argument("--set", metavar="KEY=VALUE", action="append", default=[], dest="set_values",
                   help="any dotted key, e.g. core.lethal.lethal_slope_deg=20; repeatable")


def flags_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """Dotted key -> value of the flags that were given."""
    flags: dict[str, Any] = {}
    for item in getattr(args, "set_values", []) or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise C.ConfigError(f"--set expects KEY=VALUE, got {item!r}")
        flags[key.strip()] = C.parse_scalar(value.strip())
    for attr, dotted in (("zenoh_config", "zenoh.config_file"), ("mode", "zenoh.mode"),
                         ("connect", "zenoh.connect"), ("listen", "zenoh.listen"), ("ns", "keys.ns")):
        value = getattr(args, attr, None)
        if value is not None:
            flags[dotted] = value
    return flags


def load_from_args(args: argparse.Namespace) -> C.Loaded:
    """Load the configuration the flags describe; raises :class:`ConfigError`."""
    return C.load(file=getattr(args, "config", None), flags=flags_from_args(args))


def load_client_config(args: argparse.Namespace):
    """``(config, zenoh.Config)`` for a short-lived tool that talks to a running service.

    The zenoh section is the service's, made safe for a client (never listen, never a router).
    Raises ``ValueError`` (a :class:`ConfigError`, or zenoh refusing an override) naming the item.
    """
    from slopemap.service.session import build_zenoh_config, client_section

    cfg = load_from_args(args).config
    return cfg, build_zenoh_config(client_section(cfg.zenoh))


def fail(prog: str, text: str, code: int = 2) -> int:
    """Print ``prog: text`` to stderr and return ``code`` (2: bad arguments or configuration)."""
    print(f"{prog}: {text}", file=sys.stderr)
    return code


def open_session(prog: str, conf: Any) -> Any | None:
    """A Zenoh session on ``conf``, or None after printing why it could not be opened (exit 1)."""
    import zenoh

    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        fail(prog, f"cannot open the Zenoh session: {exc}")
        return None


def configure(parser: argparse.ArgumentParser) -> None:
    add_config_flags(parser)
    parser.add_argument("--plain", action="store_true", help="omit the source comments")


def run(args: argparse.Namespace) -> int:
    try:
        loaded = load_from_args(args)
    except C.ConfigError as exc:
        print(f"slopemap config: {exc}", file=sys.stderr)
        return 2
    if not args.plain:
        print("# effective slopemap configuration; '# <source>' = default | file | env | flag")
    sys.stdout.write(C.to_toml(loaded, annotate=not args.plain))
    return 0
