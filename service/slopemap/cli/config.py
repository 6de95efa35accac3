"""`slopemap config`: print the effective configuration, what each key is and where its value came from.

The whole file is checked and printed: the service's tables and the view's ``[view]``.

The zenoh config the service would start from is built too, so a zenoh file or override that zenoh
refuses fails here (exit 2), not only when ``slopemap serve`` starts.
"""

from __future__ import annotations

import argparse
import sys

from slopemap.cli.errors import EXIT_USAGE, fail
from slopemap.cli.flags import add_config_flags, load_from_args
from slopemap.config import to_toml
from slopemap.service.session import build_zenoh_config


def configure(parser: argparse.ArgumentParser) -> None:
    add_config_flags(parser)
    parser.add_argument("--plain", action="store_true", help="omit the description and source comments")


def run(args: argparse.Namespace) -> int:
    try:
        loaded = load_from_args(args, view=True)
        build_zenoh_config(loaded.config.zenoh)  # ValueError naming the zenoh item zenoh refused
    except ValueError as exc:  # a ConfigError, or zenoh refusing the zenoh section
        return fail("slopemap config", str(exc), EXIT_USAGE)
    if not args.plain:
        print("# effective slopemap configuration: what a key is above it, where its value came from after it "
              "(default | file | env | flag)")
    sys.stdout.write(to_toml(loaded, annotate=not args.plain))
    return 0
