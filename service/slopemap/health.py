"""`slopemap health`: exit 0 when the service's liveliness token is seen, 1 when not.

Reads the same configuration as ``serve`` (``--config``, ``SLOPEMAP_*``, ``--ns``, ``--connect``...),
so ``slopemap health --config slopemap.toml`` checks the service that file configures.
With ``--status`` it also waits for one Status message and prints it as JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time


def configure(parser: argparse.ArgumentParser) -> None:
    from slopemap.configcli import add_config_flags

    add_config_flags(parser)
    parser.add_argument("--timeout", type=float, default=5.0, metavar="S",
                        help="how long to look for the service, s (default 5)")
    parser.add_argument("--status", action="store_true",
                        help="also wait for one Status message and print it as JSON")


def run(args: argparse.Namespace) -> int:
    import zenoh

    from slopemap import wire
    from slopemap.configcli import fail, load_client_config, open_session

    try:
        cfg, conf = load_client_config(args)
    except ValueError as exc:
        return fail("slopemap health", str(exc))
    keys = cfg.keys.resolved()
    deadline = time.monotonic() + args.timeout
    session = open_session("slopemap health", conf)
    if session is None:
        return 1
    try:
        alive = False
        while not alive and time.monotonic() < deadline:
            remaining = max(0.1, min(1.0, deadline - time.monotonic()))
            alive = any(r.ok is not None for r in session.liveliness().get(keys["alive"], timeout=remaining))
            if not alive:
                time.sleep(0.1)
        if not alive:
            print(f"slopemap health: no service alive on {keys['alive']} within {args.timeout:g} s", file=sys.stderr)
            return 1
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
            print(f"slopemap health: alive, but no status on {keys['status']}", file=sys.stderr)
            return 1
        status = wire.decode_status(got[0])
        print(json.dumps(status.model_dump(mode="json", by_alias=True), indent=2))
        return 0
    finally:
        session.close()
