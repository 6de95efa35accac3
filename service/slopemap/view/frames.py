"""The page's WebSocket protocol: binary tile frames out, small JSON requests in (pure, no I/O).

Tile frame (server -> page), little-endian, a 24-byte header then the cells::

    0  4s  magic b"SMT1"
    4  u8  layer, index into ``slopemap.core.layers.ALL``
    5  u8  dtype code (palette.DTYPE_CODES: 0 float32, 1 uint8, 2 int8, 3 uint16)
    6  u8  flags: bit 0 = the cells are zlib-deflated
    7  u8  0
    8  u16 tile_size T (cells per side)
    10 u16 0
    12 i32 tx, 16 i32 ty (world-anchored: the tile covers cells ix in [tx T, (tx+1) T))
    20 u32 seq of the map the cells come from
    24 T*T cells, C order, row = y, row 0 at the smallest y; unknown as in the wire contract

Everything else (window, vehicle, status, liveliness, cell values) goes as JSON text messages.
Requests (page -> server) are JSON objects checked by :func:`parse_request`; anything else is
refused with a reason, which the server counts.
"""

from __future__ import annotations

import json
import math
import struct
import zlib

import numpy as np

from slopemap.core import layers as L
from slopemap.view.palette import DTYPE_CODES

MAGIC = b"SMT1"
HEADER = struct.Struct("<4sBBBBHHiiI")
FLAG_DEFLATE = 1
#: Deflate only when it saves at least this fraction (unknown-heavy and integer tiles shrink a lot,
#: float slopes little; inflating costs the page time).
MIN_SAVING = 0.2
#: Longest request accepted, bytes.
MAX_REQUEST_BYTES = 4096
#: Most layers one request may name.
MAX_LAYERS = len(L.ALL)
_LAYER_INDEX = {name: i for i, name in enumerate(L.ALL)}
_CODE_DTYPE = {code: np.dtype(name).newbyteorder("<") for name, code in DTYPE_CODES.items()}


def encode_tile_msgpack(layer: str, tx: int, ty: int, seq: int, cells: np.ndarray, *, deflate: bool = True) -> bytes:
    """One tile frame of ``cells`` (``(T, T)``, the layer's contract dtype)."""
    t = cells.shape[0]
    if cells.shape != (t, t):
        raise ValueError(f"a tile is square, got shape {cells.shape}")
    raw = np.ascontiguousarray(cells, dtype=L.DTYPE[layer].newbyteorder("<")).tobytes()
    flags = 0
    if deflate:
        packed = zlib.compress(raw, 1)
        if len(packed) <= (1.0 - MIN_SAVING) * len(raw):
            raw, flags = packed, FLAG_DEFLATE
    code = DTYPE_CODES[L.DTYPE[layer].name]
    return HEADER.pack(MAGIC, _LAYER_INDEX[layer], code, flags, 0, t, 0, tx, ty, seq & 0xFFFFFFFF) + raw


def decode_tile_msgpack(frame: bytes) -> tuple[str, int, int, int, np.ndarray]:
    """``(layer, tx, ty, seq, cells)`` of a tile frame; ``ValueError`` saying what is wrong."""
    if len(frame) < HEADER.size:
        raise ValueError("truncated header")
    magic, layer_i, code, flags, _, t, _, tx, ty, seq = HEADER.unpack_from(frame)
    if magic != MAGIC:
        raise ValueError("bad magic")
    if layer_i >= len(L.ALL) or code not in _CODE_DTYPE:
        raise ValueError("unknown layer or dtype")
    body = frame[HEADER.size:]
    if flags & FLAG_DEFLATE:
        body = zlib.decompress(body)
    dtype = _CODE_DTYPE[code]
    if len(body) != t * t * dtype.itemsize:
        raise ValueError("bad length")
    return L.ALL[layer_i], tx, ty, seq, np.frombuffer(body, dtype=dtype).reshape(t, t)


class BadRequest(ValueError):
    """A page's request that is refused; ``reason`` is a short code counted by the server."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


def _finite(obj: dict, key: str) -> float:
    value = obj.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise BadRequest("bad_field", f"{key} must be a finite number")
    return float(value)


def parse_request(message: str | bytes) -> dict:
    """A page's request, checked: ``{"type": "select", "ns": str, "layers": [str]}`` (what to send
    it) or ``{"type": "cell", "x": m, "y": m, "id": int}`` (every layer's value at map point x, y).

    Raises :class:`BadRequest` (reasons ``binary``, ``too_long``, ``bad_json``, ``not_object``,
    ``unknown_type``, ``bad_field``).
    """
    if isinstance(message, (bytes, bytearray, memoryview)):
        raise BadRequest("binary", "requests are JSON text")
    if len(message) > MAX_REQUEST_BYTES:
        raise BadRequest("too_long", f"a request is at most {MAX_REQUEST_BYTES} bytes")
    try:
        obj = json.loads(message)
    except (ValueError, RecursionError):
        raise BadRequest("bad_json", "not JSON") from None
    if not isinstance(obj, dict):
        raise BadRequest("not_object", "a request is a JSON object")
    kind = obj.get("type")
    if kind == "select":
        ns, names = obj.get("ns"), obj.get("layers", [])
        if ns is not None and not (isinstance(ns, str) and 0 < len(ns) <= 256 and "*" not in ns):
            raise BadRequest("bad_field", "ns must be a namespace")
        if not (isinstance(names, list) and len(names) <= MAX_LAYERS and all(n in _LAYER_INDEX for n in names)):
            raise BadRequest("bad_field", f"layers must be a list of {', '.join(L.ALL)}")
        return {"type": "select", "ns": ns, "layers": list(dict.fromkeys(names))}
    if kind == "cell":
        ident = obj.get("id", 0)
        if isinstance(ident, bool) or not isinstance(ident, int) or not 0 <= ident < 2 ** 31:
            raise BadRequest("bad_field", "id must be a small integer")
        return {"type": "cell", "x": _finite(obj, "x"), "y": _finite(obj, "y"), "id": ident}
    raise BadRequest("unknown_type", "type must be select or cell")
