"""`slopemap record OUT`: the live input keys of a running system into a rosbag2 bag.

Subscribes to the cloud and pose keys (and with ``--outputs`` the CDR costmap and grid_map) and
writes every sample to ``OUT`` on the topic the ROS 2 bridge would use
(:mod:`slopemap.recording.record`). Stops after ``--duration`` s, or on SIGINT/SIGTERM; the bag is
closed properly either way.

Exit codes: 0 recorded (a key that saw no sample is warned about on stderr), 1 nothing was
recorded at all or the bag could not be written, 2 a bad option or configuration.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

from slopemap.cli.errors import EXIT_FAILURE, EXIT_USAGE, fail
from slopemap.cli.flags import add_config_flags, load_client_config
from slopemap.cli.logs import setup_logging
from slopemap.cli.numbers import positive
from slopemap.cli.session import open_client_session
from slopemap.cli.signals import stop_on_signals

PROG = "slopemap record"



def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("out", metavar="OUT", help="the rosbag2 folder to create (must not exist)")
    parser.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap", help="storage (default mcap)")
    parser.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: SIGINT/SIGTERM)")
    parser.add_argument("--outputs", action="store_true",
                        help="also record the service's CDR costmap and grid_map outputs")
    add_config_flags(parser, client=True)


def _fail(text: str) -> int:
    return fail(PROG, text, EXIT_USAGE)


def run(args: argparse.Namespace) -> int:
    from slopemap.bag import BagError, storage_plugin
    from slopemap.recording.record import Recorder

    try:
        positive("--duration", args.duration, "s")
        cfg, conf = load_client_config(args)
    except ValueError as exc:
        return _fail(str(exc))
    logger = setup_logging(cfg.log.level)
    with stop_on_signals() as stop:
        if Path(args.out).exists():
            return _fail(f"{args.out} exists already; rosbag2 bags are never overwritten")
        parent = Path(args.out).resolve().parent
        if not parent.is_dir():
            return _fail(f"{args.out}: no folder {parent}")
        try:
            storage_plugin(args.storage)
        except BagError as exc:
            return _fail(str(exc))
        session = open_client_session(PROG, conf)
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
    if recorder.written_static:
        counts += f", /tf_static {recorder.written_static} sensor extrinsic{'s' if recorder.written_static > 1 else ''}"
    extra = ""
    if recorder.skipped:
        extra += "; skipped " + ", ".join(f"{k} {v}" for k, v in recorder.skipped.items())
    if recorder.dropped:
        extra += f"; dropped {recorder.dropped} (queue full)"
    print(f"{PROG}: wrote {args.out}: {counts}{extra}", file=sys.stderr)
    if recorder.error is not None:
        return EXIT_FAILURE
    silent = [key for kind, key in recorder.keys.items()
              if not recorder.written[kind] and not recorder.skipped.get(kind)]
    if not any(recorder.written.values()):
        # A bag of nothing is almost always a wrong --ns or endpoint, not a quiet robot: fail, so a
        # script that records notices, and name the keys to check.
        why = [f"no sample on {', '.join(silent)}"] if silent else []
        if recorder.skipped:
            why.append(f"{sum(recorder.skipped.values())} undecodable samples skipped")
        # An empty bag would only block the same command, run again once the cause is fixed.
        shutil.rmtree(args.out, ignore_errors=True)
        return fail(PROG, f"nothing recorded: {'; '.join(why) or 'no sample arrived'} (wrong --ns or --connect?); "
                          f"no bag left at {args.out}", EXIT_FAILURE)
    if silent:
        # Some data is worth keeping (a bag without poses still holds the clouds), but say what is missing.
        print(f"{PROG}: warning: no sample on {', '.join(silent)}", file=sys.stderr)
    return 0
