"""`slopemap schemas`: write the JSON Schema of every message, or check the checked-in ones.

The schemas are generated from the pydantic models in :mod:`slopemap.wire.messages`; ``--check``
exits 1 and lists the files that differ from the models (or are missing).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from slopemap.wire.messages import MESSAGES

JSON_SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"


def schema_of(model: type) -> dict:
    """The JSON Schema of one message model, with ``$schema`` and ``$id`` = the message's schema string."""
    schema = model.model_json_schema(by_alias=True, mode="validation")  # type: ignore[attr-defined]
    const = schema["properties"]["schema"]["const"]
    return {"$schema": JSON_SCHEMA_DIALECT, "$id": const, **schema}


def generate() -> dict[str, str]:
    """File name -> text of every schema file."""
    return {f"{model.__name__}.schema.json": json.dumps(schema_of(model), indent=2, sort_keys=False) + "\n"
            for model in MESSAGES}


def drifted(directory: Path) -> list[str]:
    """Schema files in ``directory`` that are missing or differ from the models."""
    out = []
    for name, text in generate().items():
        path = directory / name
        if not path.is_file() or path.read_text(encoding="utf-8") != text:
            out.append(name)
    return out


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", metavar="DIR", default="schemas", help="directory of the schema files (default: schemas)")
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
    directory.mkdir(parents=True, exist_ok=True)
    for name, text in generate().items():
        (directory / name).write_text(text, encoding="utf-8")
        print(directory / name)
    return 0
