"""The JSON Schema of every message, generated from the pydantic models in
:mod:`slopemap.wire.messages`, and the check that the checked-in files still match them
(``slopemap schemas``)."""

from __future__ import annotations

import json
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
    # a model's title is its message name (PoseMessage is "Pose" on the wire)
    return {f"{model.model_config.get('title') or model.__name__}.schema.json":
            json.dumps(schema_of(model), indent=2, sort_keys=False) + "\n" for model in MESSAGES}


def drifted(directory: Path) -> list[str]:
    """Schema files in ``directory`` that are missing or differ from the models."""
    return sorted(name for names in check(directory).values() for name in names)


def check(directory: Path) -> dict[str, list[str]]:
    """The schema files of ``directory`` that do not match the models, by what is wrong:
    ``{"missing": [file name, ...], "drifted": [...]}`` (each list in contract order, maybe empty)."""
    out: dict[str, list[str]] = {"missing": [], "drifted": []}
    for name, text in generate().items():
        path = directory / name
        if not path.is_file():
            out["missing"].append(name)
        elif path.read_text(encoding="utf-8") != text:
            out["drifted"].append(name)
    return out
