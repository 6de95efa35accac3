"""The effective configuration as TOML, each value annotated with where it came from."""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from typing import Any

from slopemap.config.loading import Loaded

_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def _toml_key(key: str) -> str:
    return key if _BARE.match(key) else json.dumps(key)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{_toml_key(str(k))} = {_toml_value(v)}" for k, v in value.items()) + "}"
    if value is None:
        raise TypeError("None has no TOML form")
    return json.dumps(str(value))


def to_toml(loaded: Loaded, *, annotate: bool = True) -> str:
    """The effective configuration as TOML; with ``annotate``, each value's source as a comment.

    Unset optional values (None) are written as comments, since TOML has no null.
    """
    data = loaded.config.model_dump(mode="python")
    out: list[str] = []

    def emit_table(path: list[str], table: Mapping[str, Any]) -> None:
        scalars = [(k, v) for k, v in table.items() if not (isinstance(v, Mapping) and _is_table(path + [k], v))]
        tables = [(k, v) for k, v in table.items() if isinstance(v, Mapping) and _is_table(path + [k], v)]
        if path and (scalars or not tables):
            out.append("")
            out.append("[" + ".".join(_toml_key(p) for p in path) + "]")
        for key, value in scalars:
            dotted = ".".join(path + [key])
            note = f"  # {loaded.source_of(dotted)}" if annotate else ""
            if value is None:
                out.append(f"# {_toml_key(key)} =   (unset){note}")
            else:
                out.append(f"{_toml_key(key)} = {_toml_value(value)}{note}")
        for key, value in tables:
            emit_table(path + [key], value)

    emit_table([], data)
    return "\n".join(out).lstrip("\n") + "\n"


def _is_table(path: list[str], value: Mapping[str, Any]) -> bool:
    # zenoh.overrides keys are zenoh paths with '/', kept inline; everything else nests as tables.
    return path != ["zenoh", "overrides"] and (bool(value) or len(path) <= 2)
