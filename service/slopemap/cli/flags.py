"""The configuration flags every command that reads the service's configuration shares.

``--config``, ``--zenoh-config``, ``--mode``, ``--connect``, ``--listen``, ``--ns`` and the general
``--set KEY=VALUE``, merged over the file and the ``SLOPEMAP_*`` environment by
:func:`slopemap.config.load`. Client tools get them without ``--listen`` and ``--mode router``.
"""

from __future__ import annotations

import argparse
from typing import Any

import zenoh

from slopemap.config import Loaded, ServiceConfig, load, parse_set
from slopemap.service.session import build_zenoh_config, client_section


def add_config_flags(parser: argparse.ArgumentParser, client: bool = False) -> None:
    """The configuration flags; read them back with :func:`load_from_args`.

    ``client``: the command is a short-lived tool that talks to a running service (health,
    snapshot, record, replay --publish). Such a tool never listens and is never a router
    (:func:`~slopemap.service.session.client_section` drops both from the configuration), so it
    offers no ``--listen`` and only ``peer`` or ``client`` as ``--mode``: a flag it would ignore
    is not offered.
    """
    g = parser.add_argument_group("configuration (file, then SLOPEMAP_* environment, then these flags)")
    g.add_argument("--config", metavar="FILE", help="TOML configuration file (default: $SLOPEMAP_CONFIG)")
    g.add_argument("--zenoh-config", metavar="FILE", help="zenoh JSON5 config file (zenoh.config_file)")
    if client:
        g.add_argument("--mode", choices=("peer", "client"),
                       help="zenoh mode (zenoh.mode; a router mode in the configuration runs as peer here)")
    else:
        g.add_argument("--mode", choices=("peer", "client", "router"), help="zenoh mode (zenoh.mode)")
    g.add_argument("--connect", metavar="EP", action="append",
                   help="zenoh endpoint to connect to, e.g. tcp/10.0.0.1:7447; repeatable (zenoh.connect)")
    if not client:
        g.add_argument("--listen", metavar="EP", action="append",
                       help="zenoh endpoint to listen on; repeatable (zenoh.listen)")
    g.add_argument("--ns", metavar="NS", help="key namespace (keys.ns)")
    g.add_argument("--set", metavar="KEY=VALUE", action="append", default=[], dest="set_values",
                   help="any dotted key, e.g. core.lethal.lethal_slope_deg=20; repeatable")


def flags_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """Dotted key -> value of the flags that were given."""
    flags: dict[str, Any] = {}
    for item in getattr(args, "set_values", []) or []:
        key, value = parse_set(item)
        flags[key] = value
    for attr, dotted in (("zenoh_config", "zenoh.config_file"), ("mode", "zenoh.mode"),
                         ("connect", "zenoh.connect"), ("listen", "zenoh.listen"), ("ns", "keys.ns")):
        value = getattr(args, attr, None)
        if value is not None:
            flags[dotted] = value
    if getattr(args, "share_namespace", False):
        flags["keys.exclusive"] = False
    return flags


def load_from_args(args: argparse.Namespace, *, view: bool = False) -> Loaded:
    """Load the configuration the flags describe, with the ``[view]`` table if ``view``
    (:func:`slopemap.config.load`); raises :class:`ConfigError`."""
    return load(file=getattr(args, "config", None), flags=flags_from_args(args), view=view)


def load_client_config(args: argparse.Namespace) -> tuple[ServiceConfig, zenoh.Config]:
    """``(config, zenoh.Config)`` for a short-lived tool that talks to a running service.

    The zenoh section is the service's, made safe for a client (never listen, never a router).
    Raises ``ValueError`` (a :class:`ConfigError`, or zenoh refusing an override) naming the item.
    """
    cfg = load_from_args(args).config
    return cfg, client_zenoh_config(cfg)


def client_zenoh_config(cfg: ServiceConfig) -> zenoh.Config:
    """The zenoh config of a short-lived tool that talks to the service ``cfg`` configures
    (:func:`slopemap.service.session.client_section`); ``ValueError`` naming the item zenoh refused."""
    return build_zenoh_config(client_section(cfg.zenoh))
