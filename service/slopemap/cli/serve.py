"""`slopemap serve`: run the service until SIGTERM or SIGINT.

Exit codes: 0 stopped cleanly, 1 the Zenoh session could not be opened at run time (a port in use,
a router unreachable), 2 a bad configuration, zenoh's refusals included
(:func:`slopemap.cli.session.open_failure_code` tells the two apart).
"""

from __future__ import annotations

import argparse

import zenoh

from slopemap.cli.errors import EXIT_FAILURE, EXIT_USAGE, fail
from slopemap.cli.flags import add_config_flags, load_from_args
from slopemap.cli.logs import setup_logging
from slopemap.cli.session import open_failure_code
from slopemap.cli.signals import stop_on_signals
from slopemap.config import ConfigError
from slopemap.pipeline.segworkers import WorkersFailed
from slopemap.service.runtime import Service
from slopemap.service.exclusive import NamespaceTaken
from slopemap.service.session import zenoh_error_text

PROG = "slopemap serve"


def configure(parser: argparse.ArgumentParser) -> None:
    add_config_flags(parser)
    parser.add_argument("--share-namespace", action="store_true",
                        help="start even while another service's token is up on this namespace (keys.exclusive = "
                             "false); both then publish on the same keys")


def run(args: argparse.Namespace) -> int:
    try:
        cfg = load_from_args(args).config
    except ConfigError as exc:
        return fail(PROG, str(exc), EXIT_USAGE)
    logger = setup_logging(cfg.log.level)
    service = Service(cfg, logger)
    with stop_on_signals() as stop:
        try:
            try:
                service.start()
            except ValueError as exc:  # a zenoh override zenoh refused
                return fail(PROG, str(exc), EXIT_USAGE)
            except NamespaceTaken as exc:
                return fail(PROG, str(exc), EXIT_FAILURE)
            except WorkersFailed as exc:  # compute.segmentation_workers: they stopped with it
                return fail(PROG, str(exc), EXIT_FAILURE)
            except zenoh.ZError as exc:
                text = zenoh_error_text(exc)
                if open_failure_code(exc) == EXIT_USAGE:  # zenoh refused a value: an edit cures it
                    return fail(PROG, f"zenoh refused the configuration: {text}", EXIT_USAGE)
                logger.error("cannot open the Zenoh session: %s", text)
                return EXIT_FAILURE
            while not stop.wait(0.5):  # a timed wait lets the handler run promptly
                pass
            logger.info("%s received, stopping", stop.signal_name)
        finally:
            # No session: start() stopped before zenoh.open returned, so nothing runs, and a
            # "stopped" line would follow the one line that says why it never ran.
            if service.session is not None:
                service.close()
    return 0
