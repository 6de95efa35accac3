"""The effective configuration as TOML, each value annotated with where it came from and what it is.

A key's description is its pydantic ``Field(description=...)`` or, for the core's dataclasses, its
entry in the class docstring's ``Attributes:`` section (:func:`describe`); a table's is its field's
description or its model's docstring summary. An unset optional value says what unset means, from
the ``unset: ...`` / ``None: ...`` clause of its description.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import json
import math
import re
from collections.abc import Mapping
from typing import Any

import pydantic

from slopemap.config.loading import KeyPattern, Loaded, find_key

_BARE = re.compile(r"^[A-Za-z0-9_-]+$")
# One entry of a Google-style "Attributes:" section: "name: text", continued on deeper lines.
_ATTRIBUTE = re.compile(r"^(\s*)([A-Za-z_][A-Za-z0-9_]*): (.*)$")
# A sentence ends at a period before a capital or a digit ("... tile. 128 keeps"), outside parentheses
# ("(eqs. 4-10)").
_SENTENCE_END = re.compile(r"(?<=[^.\s][.])\s+(?=[A-Z0-9])")
_UNSET = re.compile(r"\b(?:unset|None)(?: means)?: ")
# TOML allows no control character but tab in a comment.
_CONTROL = re.compile(r"[\x00-\x08\x0a-\x1f\x7f]")


@functools.cache
def attribute_docs(cls: type) -> dict[str, str]:
    """``field -> text`` of the ``Attributes:`` section of ``cls``'s docstring, each entry's lines joined."""
    lines = inspect.cleandoc(cls.__doc__ or "").splitlines()
    try:
        start = next(i for i, line in enumerate(lines) if line.strip() == "Attributes:")
    except StopIteration:
        return {}
    base = len(lines[start]) - len(lines[start].lstrip())
    docs: dict[str, list[str]] = {}
    indent = None
    current: list[str] | None = None
    for line in lines[start + 1:]:
        if not line.strip():
            continue
        depth = len(line) - len(line.lstrip())
        if depth <= base:
            break  # the next section
        match = _ATTRIBUTE.match(line)
        if match and (indent is None or depth == indent):
            indent = depth
            current = docs.setdefault(match.group(2), [match.group(3)])
        elif current is not None:
            current.append(line.strip())
    return {name: " ".join(parts) for name, parts in docs.items()}


def _first_sentence(text: str) -> str:
    for match in _SENTENCE_END.finditer(text):
        head = text[:match.start()]
        if head.count("(") == head.count(")"):
            return head
    return text


def _one_line(text: str, *, first_sentence: bool) -> str:
    text = " ".join(text.replace("``", "").split())
    if first_sentence:
        text = _first_sentence(text)
    return _CONTROL.sub(" ", text)


def _summary(cls: type | None) -> str | None:
    """The first sentence of a model's own docstring (not an inherited or generated one)."""
    doc = cls.__dict__.get("__doc__") if cls is not None else None
    if not doc or doc.startswith(cls.__name__ + "("):  # a dataclass without a docstring gets its signature
        return None
    return _one_line(inspect.cleandoc(doc).split("\n\n")[0], first_sentence=True)


def _field_doc(pattern: KeyPattern) -> str | None:
    owner = pattern.owner
    if isinstance(owner, type) and issubclass(owner, pydantic.BaseModel):
        text = owner.model_fields[pattern.name].description
        return _one_line(text, first_sentence=False) if text else None
    if dataclasses.is_dataclass(owner):
        text = attribute_docs(owner).get(pattern.name)
        # An Attributes entry may run to a paragraph of evidence; a comment line takes its first sentence.
        return _one_line(text, first_sentence=True) if text else None
    return None


def describe(dotted: str) -> str | None:
    """A one-line description of the key ``dotted`` (a value or a table), or None if it has none.

    A table of the user's naming (``input.extrinsics.<frame>``) is described by its model; another
    table by its field's description, else by its model's docstring."""
    pattern = find_key(dotted)
    if pattern is None:
        return None
    if pattern.kind == "table" and pattern.parts[-1] == "*":
        return _summary(pattern.model)
    if pattern.kind == "table":
        return _field_doc(pattern) or _summary(pattern.model)
    return _field_doc(pattern)


def unset_meaning(description: str | None) -> str | None:
    """What an unset value means, from the ``unset: X`` or ``None: X`` clause of its description:
    X up to a ';', a sentence's end or the parenthesis the clause sits in closing."""
    text = description or ""
    match = _UNSET.search(text)
    if match is None:
        return None
    depth, end = 0, len(text)
    for i in range(match.end(), len(text)):
        char = text[i]
        if char == "(":
            depth += 1
        elif char == ")" and depth:
            depth -= 1
        elif depth == 0 and (char in ");" or (char == "." and text[i + 1:i + 2] in ("", " "))):
            end = i
            break
    return text[match.end():end].strip() or None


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
    """The effective configuration as TOML; with ``annotate``, each key's description as a comment
    line above it (:func:`describe`) and each value's source as a comment after it.

    Unset optional values (None) are written as comments, since TOML has no null, saying what
    unset means (``# mode =   (unset: Zenoh's default, peer)``).
    """
    data = loaded.config.model_dump(mode="python")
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
            note = f"  # {loaded.source_of(dotted)}" if annotate else ""
            if value is None:
                meaning = unset_meaning(describe(dotted))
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
