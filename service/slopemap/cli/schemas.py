"""`slopemap schemas`: write the JSON Schema of every message, or check the checked-in ones.

``--check`` writes nothing and exits 1 listing the files that differ from the models and, apart,
the files that are missing (all of them when the folder is not there: run outside the repository,
where ``schemas/`` is not, it says so and how to write them).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from slopemap.wire.schemas import check, generate


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", metavar="DIR", default="schemas",
                        help="directory of the schema files (default: schemas)")
    parser.add_argument("--check", action="store_true",
                        help="write nothing; exit 1 listing the files that are missing or differ "
                             "from the models")


def _check(directory: Path) -> int:
    """Exit 0 when every schema file in ``directory`` matches the models; else 1, one line per file
    (missing, or drifted) and the command that writes them."""
    if not directory.is_dir():
        print(f"slopemap schemas: --check: no folder {directory}, so no schema file to check (the repository's "
              f"are in its schemas/ folder; run from its top, or give --out DIR); write them with: "
              f"slopemap schemas --out {directory}", file=sys.stderr)
        return 1
    found = check(directory)
    for name in found["missing"]:
        print(f"schema missing: {directory / name}", file=sys.stderr)
    for name in found["drifted"]:
        print(f"schema drifted from the models: {directory / name}", file=sys.stderr)
    if found["missing"] or found["drifted"]:
        verb = "regenerate" if found["drifted"] else "write them"
        print(f"{verb} with: slopemap schemas --out {directory}", file=sys.stderr)
        return 1
    return 0


def run(args: argparse.Namespace) -> int:
    directory = Path(args.out)
    if args.check:
        return _check(directory)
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
