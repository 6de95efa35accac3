"""Declaring and checking the fields of a parameter dataclass: one helper for the core and the segmentation.

A field says what it is in its metadata, not in prose to be parsed: :func:`param` puts its one-line
description under :data:`DESCRIPTION` and, for a field that may be None, what None means under
:data:`UNSET`. ``slopemap config`` prints both; pydantic, which validates the dataclasses inside the
service's config, copies the description into its schema too (it reads ``description`` from a
dataclass field's metadata and ignores the keys it does not know).

A value out of range is a :class:`ParamError`, a ``ValueError`` carrying the field's name and a
sentence, raised by :func:`check`; the numbers are judged by :func:`number`, :func:`finite` and
:func:`integer`, which all refuse a bool (``True`` is an ``int`` to Python, never a parameter).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import field
from typing import Any

#: Metadata key of a field's one-line description.
DESCRIPTION = "description"
#: Metadata key of what a field left None (unset in the configuration) means.
UNSET = "unset"


def param(default: Any, description: str, *, unset: str | None = None) -> Any:
    """A dataclass field with ``default`` and its description (and, for an optional field, what None
    means) in its metadata: ``size_m: float = param(50.0, "window side, m")``."""
    metadata = {DESCRIPTION: description} if unset is None else {DESCRIPTION: description, UNSET: unset}
    return field(default=default, metadata=metadata)


def table(factory: Callable[[], Any], description: str) -> Any:
    """A field holding a nested parameter dataclass, made by ``factory``, with its description."""
    return field(default_factory=factory, metadata={DESCRIPTION: description})


class ParamError(ValueError):
    """A parameter out of range: ``field`` names it (dotted below a nested table), ``message`` says
    what is wrong; ``str()`` is ``"field message"``, e.g. ``lethal_slope_deg must be in (0, 90) deg,
    got 120.0``."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field} {message}")
        self.field = field
        self.message = message


def check(name: str, ok: bool, value: object, requirement: str) -> None:
    """Raise :class:`ParamError` ``name must be <requirement>, got <value>`` unless ``ok``."""
    if not ok:
        raise ParamError(name, f"must be {requirement}, got {value!r}")


def number(value: object) -> bool:
    """A real number, infinite or not; never a bool."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def finite(value: object) -> bool:
    """A finite real number; never a bool."""
    return number(value) and math.isfinite(value)  # type: ignore[arg-type]


def integer(value: object) -> bool:
    """An ``int``; never a bool."""
    return isinstance(value, int) and not isinstance(value, bool)
