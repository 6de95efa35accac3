"""`slopemap replay BAG`: a recorded drive (rosbag2, .db3 or .mcap) into the slope map.

Two modes:

- default: in this process, as fast as possible, through the service's own pipeline
  (:mod:`slopemap.recording.replay`); writes the final map (GridMap msgpack and PNG), a PNG every
  ``--png-every`` s of bag time and the run's metrics (JSON) into ``--out``, after deleting an
  earlier run's files there (a folder holding other files needs ``--force``).
- ``--publish``: into Zenoh at ``--rate`` times real time, for a running service
  (:mod:`slopemap.recording.publish`); ``--rate 0`` paces each cloud to the service's Status.

Poses come from ``--pose-topic`` (PoseStamped or Odometry) or ``--tf PARENT CHILD``; with neither,
from the bag's one Odometry/PoseStamped topic, else from /tf (:mod:`slopemap.recording.opened`).

Exit codes: 0 done, 1 a Zenoh failure or, with --publish, a service that refused clouds it was sent (said
with the reasons from its Status), 2 a bad bag, option or configuration (one line on stderr).
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from collections.abc import Callable
from typing import Any

from slopemap.cli.errors import EXIT_FAILURE, EXIT_INTERRUPTED, EXIT_USAGE, fail
from slopemap.cli.flags import add_config_flags, client_zenoh_config, load_from_args
from slopemap.cli.logs import setup_logging
from slopemap.cli.numbers import at_least
from slopemap.cli.progress import Progress
from slopemap.cli.session import open_client_session
from slopemap.cli.signals import stop_on_signals
from slopemap.client.status import StatusWatch
from slopemap.config import ConfigError, ServiceConfig

PROG = "slopemap replay"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", metavar="BAG", help="rosbag2 folder, or its .db3 / .mcap file")
    g = parser.add_argument_group("topics")
    g.add_argument("--cloud-topic", metavar="TOPIC", help="sensor_msgs/PointCloud2 topic (default: the only one)")
    g.add_argument("--pose-topic", metavar="TOPIC", help="geometry_msgs/PoseStamped or nav_msgs/Odometry topic "
                                                         "(default: the only one, else /tf)")
    g.add_argument("--tf", nargs=2, metavar=("PARENT", "CHILD"),
                   help="take vehicle poses from /tf, the transform of CHILD (vehicle) in PARENT (map)")
    o = parser.add_argument_group("offline (default)")
    o.add_argument("--out", metavar="DIR", help="write map.msgpack, map.png, metrics.json (and map_*.png) here "
                                                "(default: replay-<bag name>); an earlier run's files there are "
                                                "deleted first, and a folder holding other files is refused "
                                                "without --force")
    o.add_argument("--force", action="store_true",
                   help="write into an --out folder that holds other files too (replay's own old files are "
                        "still deleted; the others are kept)")
    o.add_argument("--png-every", type=float, default=0.0, metavar="S",
                   help="also render the map every S seconds of bag time (default: only the final map)")
    o.add_argument("--scale", type=int, default=3, help="pixels per cell in the PNGs (default 3)")
    p = parser.add_argument_group("publishing into a running service")
    p.add_argument("--publish", action="store_true", help="publish into Zenoh in real time instead")
    p.add_argument("--rate", type=float, default=1.0,
                   help="times real time (default 1); 0 = as fast as the service takes them: each cloud goes "
                        "out once the service's Status shows the one before it handled (at most 10 s each), "
                        "so none is dropped, at one cloud per publish.status_period_s of the service at best")
    p.add_argument("--tf-format", choices=("msgpack", "cdr"), default="msgpack",
                   help="poses from /tf as msgpack Pose or CDR PoseStamped (default msgpack)")
    p.add_argument("--wait", type=float, default=5.0, metavar="S",
                   help="wait up to S seconds for the service's subscribers (default 5)")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    add_config_flags(parser, client=True)


def _fail(text: str) -> int:
    return fail(PROG, text, EXIT_USAGE)


def run(args: argparse.Namespace) -> int:
    from slopemap.bag import BagError
    from slopemap.recording.replay import replay_offline, write_outputs
    from slopemap.recording.opened import bag_span, open_for_replay

    try:
        cfg = load_from_args(args).config
    except ConfigError as exc:
        return _fail(str(exc))
    try:
        at_least("--rate", args.rate, 0)
        at_least("--wait", args.wait, 0, "s")
        at_least("--png-every", args.png_every, 0, "s")
        at_least("--scale", args.scale, 1)
    except ValueError as exc:
        return _fail(str(exc))
    out = Path(args.out or f"replay-{Path(args.bag).resolve().name}")
    if not args.publish:
        problem = _check_out(out, force=args.force)
        if problem is not None:
            return _fail(problem)
    logger = setup_logging("WARNING" if args.quiet else cfg.log.level)
    try:
        source = open_for_replay(args.bag, cfg, cloud_topic=args.cloud_topic, pose_topic=args.pose_topic, tf=args.tf)
    except BagError as exc:
        return _fail(str(exc))
    try:
        if not args.quiet:
            for note in source.notes:
                print(f"{PROG}: {note}", file=sys.stderr)
        _, total_s = bag_span(source.reader)
        progress = Progress(enabled=not args.quiet)
        progress.start("replay", float(total_s), "s")
        if args.publish:
            return _run_publish(args, cfg, source, progress, logger)
        problem = _prepare_out(out)
        if problem is not None:
            return _fail(problem)
        try:
            result = replay_offline(source, out_dir=out, png_every_s=args.png_every, png_scale=args.scale,
                                    progress=progress, logger=logger)
        except BagError as exc:
            return _fail(str(exc))
        written = write_outputs(result, out, source.cfg, png_scale=args.scale)
        m = result.metrics
        rejected = ", ".join(f"{k} {v}" for k, v in m["clouds"]["rejected"].items()) or "none"
        print(f"{PROG}: {m['clouds']['processed']}/{m['clouds']['received']} clouds mapped (rejected: {rejected}); "
              f"update p50 {_ms(m['update_ms']['p50'])} p95 {_ms(m['update_ms']['p95'])} ms; "
              f"wrote {_files(len(written) + len(result.pngs))} to {out}", file=sys.stderr)
        if result.snapshot is None:
            return _fail(f"no map: no cloud could be placed ({m['last_error'] or 'no clouds'})")
        return 0
    finally:
        source.close()


def _check_out(out: Path, *, force: bool) -> str | None:
    """Why ``out`` cannot take this replay's files, or None; changes nothing, so it runs before the
    bag is opened: a folder of someone else's files is refused before any work."""
    from slopemap.recording.replay import is_replay_output

    if out.exists() and not out.is_dir():
        return f"--out {out}: is a file; give a folder"
    try:
        entries = sorted(out.iterdir()) if out.is_dir() else []
    except OSError as exc:
        return f"--out {out}: {exc.strerror or exc}"
    others = [e.name for e in entries if not (e.is_file() and is_replay_output(e.name))]
    if others and not force:
        shown = ", ".join(others[:3]) + (f" and {len(others) - 3} more" if len(others) > 3 else "")
        return (f"--out {out} holds files replay did not write ({shown}); choose an empty folder, or give "
                f"--force to write there anyway")
    return None


def _prepare_out(out: Path) -> str | None:
    """Make ``out`` (passed by :func:`_check_out`) a folder holding none of an earlier replay's
    files; the reason it cannot be, or None. An earlier run's ``map_*.png`` left beside this run's
    would read as part of it, so they go."""
    from slopemap.recording.replay import is_replay_output

    try:
        out.mkdir(parents=True, exist_ok=True)
        entries = sorted(out.iterdir())
        for entry in entries:
            if entry.is_file() and is_replay_output(entry.name):
                entry.unlink()
    except OSError as exc:
        return f"--out {out}: {exc.strerror or exc}"
    return None


def _files(n: int) -> str:
    return f"{n} file{'' if n == 1 else 's'}"


def _ms(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f}"


def _run_publish(args: argparse.Namespace, cfg: ServiceConfig, source: Any, progress: Progress,
                 logger: logging.Logger) -> int:
    from slopemap.bag import BagError
    from slopemap.recording.publish import HANDLED_TIMEOUT_S, PublishOptions, frame_advice, publish

    try:
        conf = client_zenoh_config(cfg)
    except ValueError as exc:
        return _fail(str(exc))
    keys = cfg.keys.resolved()
    watch = StatusWatch()
    with stop_on_signals() as stop:
        session = open_client_session(PROG, conf)
        try:
            status_sub = session.declare_subscriber(keys["status"], watch)
            # the service's counts before the first cloud, so that what it made of ours can be told
            before = watch.wait_first(STATUS_WAIT_S)
            options = PublishOptions(rate=args.rate, tf_format=args.tf_format, wait_s=args.wait)
            counts = publish(source, session, keys, options, stop=stop, progress=progress, logger=logger)
            after = None if stop.is_set() else watch.wait_handled(
                StatusWatch.handled(before) + counts["clouds"], STATUS_WAIT_S + HANDLED_TIMEOUT_S)
            status_sub.undeclare()
        except BagError as exc:
            return _fail(str(exc))
        finally:
            session.close()
    paced = ""
    if args.rate == 0:
        unconfirmed = counts.get("unconfirmed", 0)
        paced = f", paced to the service's Status on {keys['status']}" + \
            (f" ({unconfirmed} clouds not shown handled within {HANDLED_TIMEOUT_S:g} s)" if unconfirmed
             else " (each cloud handled before the next)")
    cloud_keys = ", ".join(dict.fromkeys(r.key for r in source.routes.values()))
    print(f"{PROG}: published {counts['clouds']} clouds on {cloud_keys} and {counts['poses']} poses on "
          f"{keys['pose']}{paced}" + (" (interrupted)" if stop.is_set() else ""), file=sys.stderr)
    if stop.is_set():
        return EXIT_INTERRUPTED
    return _service_verdict(before, watch.latest if after is None else after, counts["clouds"], keys["status"],
                            lambda: frame_advice(source))


#: how long to wait for the service's Status (published every publish.status_period_s, 1 s by default), s
STATUS_WAIT_S = 2.5


def _service_verdict(before: Any, after: Any, sent: int, status_key: str,
                     frame_advice: Callable[[], list[str]] = list) -> int:
    """0 when the service's Status shows it took the clouds sent; else one line with what it said of
    them (refused, by reason, with its last error), and exit 1. When it refused clouds as
    ``unknown_frame``, the lines of ``frame_advice()`` follow (the extrinsic and frames it needs):
    only then, since a service that places the clouds needs no advice."""
    if after is None:
        print(f"{PROG}: no Status on {status_key}: cannot tell what the service made of the clouds", file=sys.stderr)
        return 0 if sent == 0 else EXIT_FAILURE

    def delta(name: str) -> int:
        return after.counters.get(name, 0) - (before.counters.get(name, 0) if before is not None else 0)

    refused = {k[len("clouds_rejected_"):]: delta(k) for k in after.counters
               if k.startswith("clouds_rejected_") and delta(k) > 0}
    processed = delta("clouds_processed")
    if not refused:
        print(f"{PROG}: the service mapped {processed} of them", file=sys.stderr)
        return 0
    reasons = ", ".join(f"{reason} {n}" for reason, n in sorted(refused.items(), key=lambda kv: -kv[1]))
    print(f"{PROG}: the service refused {sum(refused.values())} of the {sent} clouds ({reasons}) and mapped "
          f"{processed}; its last error: {after.last_error}", file=sys.stderr)
    if "unknown_frame" in refused:
        for line in frame_advice():
            print(f"{PROG}: {line}" if not line.startswith(" ") else line, file=sys.stderr)
    return EXIT_FAILURE
