"""`slopemap schemas`: write the JSON Schema of every message, or check the checked-in ones.

``--check`` writes nothing and exits 1 listing the files that differ from the models (or are
missing).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from slopemap.wire.schemas import drifted, generate


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", metavar="DIR", default="schemas",
                        help="directory of the schema files (default: schemas)")
    parser.add_argument("--check", action="store_true",
                        help="write nothing; exit 1 listing the files that differ from the models")


def run(args: argparse.Namespace) -> int:
    directory = Path(args.out)
    if args.check:
        bad = drifted(directory)
        for name in bad:
            print(f"schema drifted from the models: {directory / name}", file=sys.stderr)
        if bad:
            print("regenerate with: slopemap schemas --out " + str(directory), file=sys.stderr)
        return 1 if bad else 0
    if directory.exists() and not directory.is_dir():
        print(f"slopemap schemas: --out {directory}: is a file; give a folder", file=sys.stderr)
        return 2
    try:
        directory.mkdir(parents=True, exist_ok=True)
        for name, text in generate().items():
            (directory / name).write_text(text, encoding="utf-8")
            print(directory / name)
    except OSError as exc:
        print(f"slopemap schemas: --out {directory}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    return 0
