"""`slopemap health`: exit 0 when the service's liveliness token is seen, 1 when not.

Reads the same configuration as ``serve`` (``--config``, ``SLOPEMAP_*``, ``--ns``, ``--connect``...),
so ``slopemap health --config slopemap.toml`` checks the service that file configures.
With ``--status`` it also waits for one Status message and prints it as JSON.
"""

from __future__ import annotations

import argparse
import json
import threading
import time

import zenoh

from slopemap import wire
from slopemap.cli.errors import EXIT_FAILURE, fail
from slopemap.cli.flags import add_config_flags, load_client_config
from slopemap.cli.numbers import positive
from slopemap.cli.session import open_client_session


PROG = "slopemap health"


def configure(parser: argparse.ArgumentParser) -> None:
    add_config_flags(parser, client=True)
    parser.add_argument("--timeout", type=float, default=5.0, metavar="S",
                        help="how long to look for the service, s (default 5)")
    parser.add_argument("--status", action="store_true",
                        help="also wait for one Status message and print it as JSON")


def run(args: argparse.Namespace) -> int:
    try:
        positive("--timeout", args.timeout, "s")
        cfg, conf = load_client_config(args)
    except ValueError as exc:
        return fail(PROG, str(exc))
    keys = cfg.keys.resolved()
    deadline = time.monotonic() + args.timeout
    session = open_client_session(PROG, conf)
    try:
        alive = False
        while not alive and time.monotonic() < deadline:
            remaining = max(0.1, min(1.0, deadline - time.monotonic()))
            alive = any(r.ok is not None for r in session.liveliness().get(keys["alive"], timeout=remaining))
            if not alive:
                time.sleep(0.1)
        if not alive:
            return fail(PROG, f"no service alive on {keys['alive']} within {args.timeout:g} s", EXIT_FAILURE)
        if not args.status:
            print(f"alive: {keys['alive']}")
            return 0
        got: list[bytes] = []
        event = threading.Event()

        def on_status(sample: zenoh.Sample) -> None:
            if not got:
                got.append(sample.payload.to_bytes())
                event.set()

        sub = session.declare_subscriber(keys["status"], on_status)
        event.wait(max(0.0, deadline - time.monotonic()) + cfg.publish.status_period_s)
        sub.undeclare()
        if not got:
            return fail(PROG, f"alive, but no status on {keys['status']}", EXIT_FAILURE)
        status = wire.decode_status_msgpack(got[0])
        print(json.dumps(status.model_dump(mode="json", by_alias=True), indent=2))
        return 0
    finally:
        session.close()
