"""RIHS01 type hashes (REP-2011), computed from message definitions without a ROS install.

ROS 2 (Iron and later) names every interface type by a hash of its description: the type and
each type it refers to, as ``type_description_interfaces/msg/TypeDescription`` holds them. The
hash is SHA-256 over that description's JSON, as ``rosidl_generator_type_description`` writes it:

- ``{"type_description": <the type>, "referenced_type_descriptions": [<each type it uses,
  directly or not, sorted by name>]}``;
- a type is ``{"type_name": "pkg/msg/Name", "fields": [...]}``, fields in declaration order,
  constants left out; a field is ``{"name", "type": {"type_id", "capacity", "string_capacity",
  "nested_type_name"}}`` (default values are dropped before hashing);
- ``type_id`` is ``FieldType``'s: the element's id, plus 48 for a fixed array, 96 for a bounded
  sequence, 144 for an unbounded one; ``capacity`` is the array size or the bound;
- ``json.dumps`` with ``", "`` and ``": "`` separators, keys in that order, ASCII only.

The result is ``RIHS01_`` and the hex digest. rmw_zenoh puts it into every data key and
liveliness token, so a type whose hash differs by a bit never meets its peer.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from typing import Any

from rosbags.interfaces import Nodetype

#: ``type_description_interfaces/msg/FieldType`` ids of the element types.
FIELD_TYPE_IDS: Mapping[str, int] = {
    "nested": 1, "int8": 2, "uint8": 3, "int16": 4, "uint16": 5, "int32": 6, "uint32": 7, "int64": 8,
    "uint64": 9, "float32": 10, "float64": 11, "float128": 12, "char": 13, "wchar": 14, "bool": 15,
    "byte": 16, "string": 17, "wstring": 18, "fixed_string": 19, "fixed_wstring": 20,
    "bounded_string": 21, "bounded_wstring": 22,
}
ARRAY, BOUNDED_SEQUENCE, UNBOUNDED_SEQUENCE = 48, 96, 144
PREFIX = "RIHS01_"
#: the field rosidl gives a message without members (``std_msgs/msg/Empty``)
EMPTY_MEMBER = ("structure_needs_at_least_one_member", (Nodetype.BASE, ("uint8", 0)))


def _field(name: str, desc: Any, nested: list[str]) -> dict[str, Any]:
    kind, rest = desc
    offset, capacity = 0, 0
    if kind == Nodetype.ARRAY:
        (kind, rest), capacity = rest
        offset = ARRAY
    elif kind == Nodetype.SEQUENCE:
        (kind, rest), bound = rest
        offset, capacity = (BOUNDED_SEQUENCE, bound) if bound else (UNBOUNDED_SEQUENCE, 0)
    string_capacity, nested_name = 0, ""
    if kind == Nodetype.NAME:
        type_id, nested_name = FIELD_TYPE_IDS["nested"], rest
        nested.append(rest)
    else:
        base, bound = rest
        if base == "string" and bound:
            type_id, string_capacity = FIELD_TYPE_IDS["bounded_string"], bound
        else:
            type_id = FIELD_TYPE_IDS[base]
    return {"name": name, "type": {"type_id": offset + type_id, "capacity": capacity,
                                   "string_capacity": string_capacity, "nested_type_name": nested_name}}


def _individual(fielddefs: Mapping[str, Any], type_name: str, nested: list[str]) -> dict[str, Any]:
    if type_name not in fielddefs:
        raise KeyError(f"no definition of {type_name}")
    fields = list(fielddefs[type_name][1]) or [EMPTY_MEMBER]
    return {"type_name": type_name, "fields": [_field(n, d, nested) for n, d in fields]}


def type_description(fielddefs: Mapping[str, Any], type_name: str) -> dict[str, Any]:
    """The hashed form of ``type_name``'s description, from a rosbags typestore's ``fielddefs``."""
    referenced: dict[str, dict[str, Any]] = {}
    pending: list[str] = []
    top = _individual(fielddefs, type_name, pending)
    while pending:
        name = pending.pop()
        if name not in referenced and name != type_name:
            referenced[name] = _individual(fielddefs, name, pending)
    return {"type_description": top, "referenced_type_descriptions": [referenced[k] for k in sorted(referenced)]}


def rihs01(fielddefs: Mapping[str, Any], type_name: str) -> str:
    """``RIHS01_<sha256 hex>`` of ``type_name``."""
    text = json.dumps(type_description(fielddefs, type_name), ensure_ascii=True, allow_nan=False,
                      separators=(", ", ": "), sort_keys=False)
    return PREFIX + hashlib.sha256(text.encode("utf-8")).hexdigest()
