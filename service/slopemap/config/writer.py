"""The effective configuration as TOML, each value annotated with where it came from and what it is.

Everything said about a key is read from its field's metadata, never from prose (:func:`describe`):
a pydantic field's ``description`` and, in its ``json_schema_extra``, what unset means
(:data:`~slopemap.core.fields.UNSET`) and, for a dict of tables, what each table is
(:data:`~slopemap.config.schema.ENTRY`); a core dataclass field's ``metadata`` holds the same under
:data:`~slopemap.core.fields.DESCRIPTION` and :data:`~slopemap.core.fields.UNSET`
(:func:`slopemap.core.fields.param`). An unset optional value is written as a comment saying what
unset means.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from collections.abc import Mapping
from typing import Any, NamedTuple

import pydantic

from slopemap.config.loading import Loaded, find_key
from slopemap.config.schema import ENTRY
from slopemap.core.fields import DESCRIPTION, UNSET

_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


class FieldDoc(NamedTuple):
    """What a field's metadata says of it: its description, what unset means, and (a dict of tables)
    what each of its tables is; None where it says nothing."""

    description: str | None
    unset: str | None = None
    entry: str | None = None


def field_doc(owner: type, name: str) -> FieldDoc:
    """The metadata of field ``name`` of ``owner``, a pydantic model or a parameter dataclass."""
    if isinstance(owner, type) and issubclass(owner, pydantic.BaseModel):
        info = owner.model_fields[name]
        extra = info.json_schema_extra if isinstance(info.json_schema_extra, Mapping) else {}
        return FieldDoc(info.description, extra.get(UNSET), extra.get(ENTRY))  # type: ignore[arg-type]
    if dataclasses.is_dataclass(owner):
        metadata = next(f.metadata for f in dataclasses.fields(owner) if f.name == name)
        return FieldDoc(metadata.get(DESCRIPTION), metadata.get(UNSET))
    return FieldDoc(None)


def describe(dotted: str) -> str | None:
    """The one-line description of the key ``dotted`` (a value or a table) as ``slopemap config``
    prints it, or None if it has none: its field's description, with what unset means for an optional
    value; a table of the user's naming (``input.extrinsics.<frame>``) by the entry of the dict
    holding it."""
    pattern = find_key(dotted)
    if pattern is None:
        return None
    doc = field_doc(pattern.owner, pattern.name)
    if pattern.kind == "table" and pattern.parts[-1] == "*":
        return doc.entry
    if doc.unset is not None and doc.description is not None:
        return f"{doc.description} (unset: {doc.unset})"
    return doc.description


def unset_meaning(dotted: str) -> str | None:
    """What leaving the key ``dotted`` unset (None) means, from its field's metadata; None if it says nothing."""
    pattern = find_key(dotted)
    return None if pattern is None or pattern.kind != "leaf" else field_doc(pattern.owner, pattern.name).unset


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
    if isinstance(value, Mapping):  # an unset key of an inline table is left out: TOML has no null
        return "{" + ", ".join(f"{_toml_key(str(k))} = {_toml_value(v)}" for k, v in value.items()
                               if v is not None) + "}"
    if value is None:
        raise TypeError("None has no TOML form")
    return json.dumps(str(value))


def to_toml(loaded: Loaded, *, annotate: bool = True) -> str:
    """The effective configuration as TOML (the service's tables, then the view's when ``loaded`` has
    them); with ``annotate``, each key's description as a comment line above it (:func:`describe`)
    and each value's origin as a comment after it.

    Unset optional values (None) are written as comments, since TOML has no null, saying what
    unset means (``# mode =   (unset: Zenoh's default, peer)``).
    """
    data = loaded.config.model_dump(mode="python")
    if loaded.view_config is not None:
        data.update(loaded.view_config.model_dump(mode="python"))
    out: list[str] = []

    def emit_description(dotted: str) -> None:
        text = describe(dotted) if annotate else None
        if text:
            out.append(f"# {text}")

    def emit_table(path: list[str], table: Mapping[str, Any]) -> None:
        scalars = [(k, v) for k, v in table.items() if not (isinstance(v, Mapping) and _is_table(path + [k], v))]
        tables = [(k, v) for k, v in table.items() if isinstance(v, Mapping) and _is_table(path + [k], v)]
        if path and (scalars or not tables):
            out.append("")
            emit_description(".".join(path))
            out.append("[" + ".".join(_toml_key(p) for p in path) + "]")
        for key, value in scalars:
            dotted = ".".join(path + [key])
            emit_description(dotted)
            note = f"  # {loaded.origin_of(dotted)}" if annotate else ""
            if value is None:
                meaning = unset_meaning(dotted)
                out.append(f"# {_toml_key(key)} =   (unset{': ' + meaning if meaning else ''}){note}")
            else:
                out.append(f"{_toml_key(key)} = {_toml_value(value)}{note}")
        for key, value in tables:
            emit_table(path + [key], value)

    emit_table([], data)
    return "\n".join(out).lstrip("\n") + "\n"


def _is_table(path: list[str], value: Mapping[str, Any]) -> bool:
    # zenoh.overrides keys are zenoh paths with '/', kept inline; everything else nests as tables.
    return path != ["zenoh", "overrides"] and (bool(value) or len(path) <= 2)
