"""`slopemap record OUT`: the live input keys of a running system into a rosbag2 bag.

Subscribes to the cloud and pose keys (and with ``--outputs`` the CDR costmap and grid_map) and
writes every sample to ``OUT`` on the topic the ROS 2 bridge would use
(:mod:`slopemap.recording.record`). Stops after ``--duration`` s, or on SIGINT/SIGTERM; the bag is
closed properly either way.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from slopemap.cli.errors import EXIT_FAILURE, EXIT_USAGE, fail
from slopemap.cli.flags import add_config_flags, load_client_config
from slopemap.cli.logs import setup_logging
from slopemap.cli.session import open_client_session
from slopemap.cli.signals import stop_on_signals

PROG = "slopemap record"



def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("out", metavar="OUT", help="the rosbag2 folder to create (must not exist)")
    parser.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap", help="storage (default mcap)")
    parser.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: SIGINT/SIGTERM)")
    parser.add_argument("--outputs", action="store_true",
                        help="also record the service's CDR costmap and grid_map outputs")
    add_config_flags(parser)


def _fail(text: str) -> int:
    return fail(PROG, text, EXIT_USAGE)


def run(args: argparse.Namespace) -> int:
    from slopemap.bag import BagError, storage_plugin
    from slopemap.recording.record import Recorder

    try:
        cfg, conf = load_client_config(args)
    except ValueError as exc:
        return _fail(str(exc))
    if args.duration is not None and not args.duration > 0:
        return _fail(f"--duration must be > 0 s, got {args.duration}")
    logger = setup_logging(cfg.log.level)
    with stop_on_signals() as stop:
        if Path(args.out).exists():
            return _fail(f"{args.out} exists already; rosbag2 bags are never overwritten")
        try:
            storage_plugin(args.storage)
        except BagError as exc:
            return _fail(str(exc))
        session = open_client_session(PROG, conf)
        if session is None:
            return EXIT_FAILURE
        recorder = Recorder(session, cfg, args.out, args.storage, outputs=args.outputs, logger=logger)
        try:
            try:
                recorder.start()
            except BagError as exc:
                return _fail(str(exc))
            print(f"{PROG}: recording {', '.join(recorder.keys.values())} to {args.out}", file=sys.stderr)
            deadline = None if args.duration is None else time.monotonic() + args.duration
            while not stop.is_set() and recorder.error is None:
                remaining = 0.5 if deadline is None else min(0.5, deadline - time.monotonic())
                if remaining <= 0:
                    break
                stop.wait(remaining)
        finally:
            recorder.stop()
            session.close()
    counts = ", ".join(f"{recorder.topics[k]} {n}" for k, n in recorder.written.items())
    extra = ""
    if recorder.skipped:
        extra += "; skipped " + ", ".join(f"{k} {v}" for k, v in recorder.skipped.items())
    if recorder.dropped:
        extra += f"; dropped {recorder.dropped} (queue full)"
    print(f"{PROG}: wrote {args.out}: {counts}{extra}", file=sys.stderr)
    return EXIT_FAILURE if recorder.error is not None else 0
