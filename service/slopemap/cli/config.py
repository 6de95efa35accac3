"""`slopemap config`: print the effective configuration and where each value came from."""

from __future__ import annotations

import argparse
import sys

from slopemap.cli.errors import EXIT_USAGE, fail
from slopemap.cli.flags import add_config_flags, load_from_args
from slopemap.config import ConfigError, to_toml


def configure(parser: argparse.ArgumentParser) -> None:
    add_config_flags(parser)
    parser.add_argument("--plain", action="store_true", help="omit the source comments")


def run(args: argparse.Namespace) -> int:
    try:
        loaded = load_from_args(args)
    except ConfigError as exc:
        return fail("slopemap config", str(exc), EXIT_USAGE)
    if not args.plain:
        print("# effective slopemap configuration; '# <source>' = default | file | env | flag")
    sys.stdout.write(to_toml(loaded, annotate=not args.plain))
    return 0
