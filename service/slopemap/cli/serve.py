"""`slopemap serve`: run the service until SIGTERM or SIGINT.

Exit codes: 0 stopped cleanly, 1 the Zenoh session could not be opened, 2 a bad configuration.
"""

from __future__ import annotations

import argparse

import zenoh

from slopemap.cli.errors import EXIT_FAILURE, EXIT_USAGE, fail
from slopemap.cli.flags import add_config_flags, load_from_args
from slopemap.cli.logs import setup_logging
from slopemap.cli.signals import stop_on_signals
from slopemap.config import ConfigError
from slopemap.service.service import Service

PROG = "slopemap serve"


def configure(parser: argparse.ArgumentParser) -> None:
    add_config_flags(parser)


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
            except zenoh.ZError as exc:
                logger.error("cannot open the Zenoh session: %s", exc)
                return EXIT_FAILURE
            while not stop.wait(0.5):  # a timed wait lets the handler run promptly
                pass
            logger.info("%s received, stopping", stop.signal_name)
        finally:
            service.close()
    return 0
