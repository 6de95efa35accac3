"""`slopemap view`: watch a running service live in a browser (and, with ``--foxglove``, in
Foxglove). A Zenoh client like ``snapshot``: it subscribes to the service's tiles, pose, Status and
liveliness and queries ``latest``; it never runs inside the service."""

from __future__ import annotations

import argparse
import asyncio
import signal
import sys

from slopemap.cli.errors import EXIT_FAILURE, fail
from slopemap.cli.flags import add_config_flags, client_zenoh_config, load_from_args
from slopemap.cli.logs import setup_logging
from slopemap.cli.session import open_client_session

PROG = "slopemap view"


def configure(parser: argparse.ArgumentParser) -> None:
    add_config_flags(parser, client=True)
    parser.add_argument("--host", help="address to serve the page on (view.host, default 127.0.0.1)")
    parser.add_argument("--port", type=int, help="TCP port of the page (view.port, default 8090)")
    parser.add_argument("--foxglove", action="store_true", default=None,
                        help="also run a Foxglove WebSocket server (view.foxglove)")
    parser.add_argument("--foxglove-port", type=int, metavar="PORT",
                        help="port of the Foxglove server (view.foxglove_port, default 8765)")


def _view_flags(args: argparse.Namespace) -> None:
    """The view's own flags as ``--set`` items, so they are validated with the config and named by key."""
    for attr, key in (("host", "view.host"), ("port", "view.port"), ("foxglove", "view.foxglove"),
                      ("foxglove_port", "view.foxglove_port")):
        value = getattr(args, attr, None)
        if value is not None:
            args.set_values = [*args.set_values, f"{key}={str(value).lower() if value is True else value}"]


def run(args: argparse.Namespace) -> int:
    try:
        _view_flags(args)
        loaded = load_from_args(args, view=True)  # the service's tables and the view's own
        cfg, view = loaded.config, loaded.view
        conf = client_zenoh_config(cfg)
    except ValueError as exc:
        return fail(PROG, str(exc))
    setup_logging(cfg.log.level, "foxglove")  # the SDK's server logs through Python logging
    from slopemap.view.server import ViewServer

    session = open_client_session(PROG, conf)
    bridge = None
    try:
        server = ViewServer(session, cfg, view)
        if view.foxglove:
            from slopemap.view.foxglove_bridge import FoxgloveBridge

            try:
                bridge = FoxgloveBridge(server, view.host, view.foxglove_port)
            except RuntimeError as exc:
                return fail(PROG, f"cannot start the Foxglove server on {view.host}:{view.foxglove_port}: "
                                  f"{exc}", EXIT_FAILURE)
        return asyncio.run(_main(server, view.host, view.port, bridge))
    finally:
        if bridge is not None:
            bridge.close()
        session.close()


async def _main(server, host: str, port: int, bridge) -> int:
    from slopemap.view.server import serve

    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)

    def ready(url: str) -> None:
        extra = f"; Foxglove on ws://{host}:{bridge.port}" if bridge is not None else ""
        print(f"{PROG}: serving {url} (namespace {server.cfg.keys.ns}){extra}", flush=True)

    try:
        if bridge is not None:
            bridge.start()
        await serve(server, host, port, stop, ready)
    except OSError as exc:
        print(f"{PROG}: cannot serve on {host}:{port}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_FAILURE
    return 0
