"""msgpack codecs of the messages (``use_bin_type=True`` out, ``raw=False`` in).

Arrays travel as ``bin`` and are read back with ``np.frombuffer`` (no copy past msgpack's own).
The hot paths (a cloud in, every tile out) do not run pydantic over the big ``data`` bytes:
decoding validates the message with the strict model (which keeps the same ``bytes`` object), and
the tile encoder packs the constant part of the map once per update.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import msgpack
import numpy as np

from slopemap import __version__
from slopemap.core.layers import unknown_value
from slopemap.core import tiles
from slopemap.core.pose import Pose
from slopemap.core.snapshot import MapSnapshot
from slopemap.wire import messages
from slopemap.wire.errors import DEFAULT_LIMITS, DecodeLimits, WireError
from slopemap.wire.pointcloud import pack_points


def pack(obj: Any) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def unpack(payload: bytes | memoryview, *, limits: DecodeLimits = DEFAULT_LIMITS) -> Any:
    """``msgpack.unpackb`` with every failure raised as :class:`WireError`."""
    limits.check_payload(payload)
    try:
        return msgpack.unpackb(payload, raw=False, use_list=True, strict_map_key=True)
    except msgpack.ExtraData:
        raise WireError("bad_msgpack", "trailing bytes after the message") from None
    except ValueError as exc:
        if "incomplete" in str(exc) or "exceeds max_" in str(exc):  # a length longer than the payload
            raise WireError("truncated", "msgpack payload ends early") from None
        raise WireError("bad_msgpack", f"not msgpack: {exc}") from None
    except Exception as exc:  # FormatError, StackError, UnicodeDecodeError, TypeError, ...
        raise WireError("bad_msgpack", f"not msgpack: {type(exc).__name__}: {exc}") from None


def _dump(model: messages._Model) -> bytes:
    return pack(model.model_dump(by_alias=True))


def encode_message_msgpack(model: messages._Model) -> bytes:
    """Any message model as msgpack."""
    return _dump(model)


def _time(stamp_ns: int) -> dict[str, int]:
    sec, nanosec = divmod(int(stamp_ns), messages.NSEC_PER_SEC)
    return {"sec": sec, "nanosec": nanosec}


def header(stamp_ns: int, frame_id: str) -> dict[str, Any]:
    """A std_msgs/Header map."""
    return {"stamp": _time(stamp_ns), "frame_id": frame_id}


def stamp_ns_of(h: messages.Header) -> int:
    return h.stamp.sec * messages.NSEC_PER_SEC + h.stamp.nanosec


def _pose_body(position: Sequence[float], orientation: Sequence[float]) -> dict[str, Any]:
    return {"position": {"x": float(position[0]), "y": float(position[1]), "z": float(position[2])},
            "orientation": {"x": float(orientation[0]), "y": float(orientation[1]),
                            "z": float(orientation[2]), "w": float(orientation[3])}}


def array_map(array: np.ndarray) -> dict[str, Any]:
    """An Array map: dtype, shape, little-endian C-order bytes."""
    a = np.ascontiguousarray(array, dtype=array.dtype.newbyteorder("<"))
    return {"dtype": a.dtype.name, "shape": [int(a.shape[0]), int(a.shape[1])], "data": a.tobytes()}


# ---------------------------------------------------------------------------------------------
# Inputs


def encode_cloud_msgpack(xyz: np.ndarray, roughness: np.ndarray | None, stamp_ns: int, frame_id: str,
                         *, roughness_field: str = "roughness") -> bytes:
    """A GroundCloud of one unordered row (see :func:`~slopemap.wire.pointcloud.pack_points`)."""
    fields, point_step, data = pack_points(xyz, roughness, roughness_field=roughness_field)
    n = len(xyz)
    return pack({
        "schema": messages.GROUND_CLOUD_SCHEMA, "header": header(stamp_ns, frame_id), "height": 1, "width": n,
        "fields": fields, "is_bigendian": False, "point_step": point_step, "row_step": point_step * n,
        "data": data, "is_dense": bool(np.isfinite(np.asarray(xyz)).all()),
    })


def encode_pose_msgpack(pose: Pose, frame_id: str) -> bytes:
    """A Pose (geometry_msgs/PoseStamped) message."""
    return pack({"schema": messages.POSE_SCHEMA, "header": header(pose.stamp_ns, frame_id),
                 "pose": _pose_body(pose.position, pose.orientation)})


def decode_ground_cloud(payload: bytes | memoryview, *, limits: DecodeLimits = DEFAULT_LIMITS) -> messages.GroundCloud:
    """The validated GroundCloud model of a msgpack payload (``data`` not yet interpreted)."""
    return messages.validate(messages.GroundCloud, unpack(payload, limits=limits))  # type: ignore[return-value]


def decode_pose_message(payload: bytes | memoryview, *, limits: DecodeLimits = DEFAULT_LIMITS) -> messages.PoseMessage:
    return messages.validate(messages.PoseMessage, unpack(payload, limits=limits))  # type: ignore[return-value]


# ---------------------------------------------------------------------------------------------
# Outputs


def _check_layers(snapshot: MapSnapshot, layers: Iterable[str] | None) -> list[str]:
    names = list(snapshot.layers) if layers is None else list(layers)
    for n in names:
        if n not in snapshot.layers:
            raise WireError("unknown_layer", f"no layer {n!r}; have {', '.join(snapshot.layers)}", field="layers")
    return names


def tile_message(snapshot: MapSnapshot, layer: str, tx: int, ty: int, tile_size: int, frame_id: str) -> dict[str, Any]:
    r = float(snapshot.resolution_m)
    return {
        "schema": messages.TILE_SCHEMA, "header": header(snapshot.stamp_ns, frame_id), "layer": layer,
        "seq": int(snapshot.seq), "resolution": r, "tile_size": int(tile_size), "tx": int(tx), "ty": int(ty),
        "origin": {"x": tx * tile_size * r, "y": ty * tile_size * r},
        "array": array_map(tiles.extract_tile(snapshot, layer, tx, ty, tile_size)),
    }


def encode_tile_msgpack(snapshot: MapSnapshot, layer: str, tx: int, ty: int, tile_size: int, frame_id: str) -> bytes:
    """The Tile of ``layer`` at ``(tx, ty)``."""
    _check_layers(snapshot, [layer])
    return pack(tile_message(snapshot, layer, tx, ty, tile_size, frame_id))


def _bin_header(n: int) -> bytes:
    if n < 256:
        return b"\xc4" + n.to_bytes(1, "big")
    if n < 65536:
        return b"\xc5" + n.to_bytes(2, "big")
    return b"\xc6" + n.to_bytes(4, "big")


def encode_tiles_msgpack(snapshot: MapSnapshot, layers: Iterable[str] | None, tile_size: int,
                 frame_id: str) -> list[tuple[str, bytes]]:
    """Every tile overlapping the window, for each of ``layers`` (None: all of the snapshot's).

    Returns ``[(f"{layer}/{tx}/{ty}", payload), ...]``, layer by layer, tiles row-major. The bytes are
    identical to :func:`encode_tile_msgpack`'s (which uses :func:`slopemap.core.tiles.extract_tile`); here the
    constant part of the message is packed once and each layer is padded to whole tiles once.
    """
    names = _check_layers(snapshot, layers)
    if tile_size < 1:
        raise ValueError(f"tile_size must be >= 1, got {tile_size}")
    r = float(snapshot.resolution_m)
    rows, cols = snapshot.shape
    indices = tiles.tile_indices(snapshot.origin_ix, snapshot.origin_iy, (rows, cols), tile_size)
    packer = msgpack.Packer(use_bin_type=True)
    # Keys in the order tile_message uses, so the bytes match encode_tile_msgpack exactly.
    head = (b"\x8a" + packer.pack("schema") + packer.pack(messages.TILE_SCHEMA)
            + packer.pack("header") + packer.pack(header(snapshot.stamp_ns, frame_id)))
    after_layer = (packer.pack("seq") + packer.pack(int(snapshot.seq)) + packer.pack("resolution") + packer.pack(r)
                   + packer.pack("tile_size") + packer.pack(int(tile_size)))
    k_layer, k_tx, k_ty, k_origin = packer.pack("layer"), packer.pack("tx"), packer.pack("ty"), packer.pack("origin")
    k_array = packer.pack("array")
    shape_part = packer.pack("shape") + packer.pack([int(tile_size), int(tile_size)])
    # One padded, tile-aligned copy of each layer (unknown outside the window); every tile is then
    # a slice of it, so no tile needs its own unknown-fill.
    tx0, ty0 = indices[0]
    tx1, ty1 = indices[-1]
    pad_rows, pad_cols = (ty1 - ty0 + 1) * tile_size, (tx1 - tx0 + 1) * tile_size
    r_off, c_off = snapshot.origin_iy - ty0 * tile_size, snapshot.origin_ix - tx0 * tile_size
    per_tile = []
    for tx, ty in indices:
        xy = (k_tx + packer.pack(int(tx)) + k_ty + packer.pack(int(ty)) + k_origin
              + packer.pack({"x": tx * tile_size * r, "y": ty * tile_size * r}))
        per_tile.append((f"/{tx}/{ty}", (ty - ty0) * tile_size, (tx - tx0) * tile_size, xy))
    out: list[tuple[str, bytes]] = []
    join = b"".join
    for name in names:
        src = snapshot.layers[name]
        dtype = src.dtype.newbyteorder("<")
        padded = np.full((pad_rows, pad_cols), unknown_value(name), dtype=dtype)
        padded[r_off:r_off + rows, c_off:c_off + cols] = src
        arr_head = k_array + b"\x83" + packer.pack("dtype") + packer.pack(dtype.name) + shape_part + packer.pack("data")
        prefix = head + k_layer + packer.pack(name) + after_layer
        suffix_head = arr_head + _bin_header(tile_size * tile_size * dtype.itemsize)
        for key, r0, c0, xy in per_tile:
            data = padded[r0:r0 + tile_size, c0:c0 + tile_size].tobytes()
            out.append((name + key, join((prefix, xy, suffix_head, data))))
    return out


def encode_grid_map_msgpack(snapshot: MapSnapshot, layers: Iterable[str] | None, frame_id: str, *,
                   age_s: float | None = None, stale: bool | None = None) -> bytes:
    """The GridMap of the whole window for ``layers`` (None: all of the snapshot's).

    ``age_s`` and ``stale`` (optional fields) say how old the data behind the map is.
    """
    names = _check_layers(snapshot, layers)
    rows, cols = snapshot.shape
    ox, oy = snapshot.origin_m
    v = snapshot.vehicle
    msg = {
        "schema": messages.GRID_MAP_SCHEMA, "header": header(snapshot.stamp_ns, frame_id), "seq": int(snapshot.seq),
        "resolution": float(snapshot.resolution_m), "origin": {"x": float(ox), "y": float(oy)},
        "shape": [int(rows), int(cols)], "vehicle": _pose_body(v.position, v.orientation),
        "layers": {n: array_map(snapshot.layers[n]) for n in names},
    }
    if age_s is not None:
        msg["age_s"] = float(age_s)
    if stale is not None:
        msg["stale"] = bool(stale)
    return pack(msg)


def decode_grid_map_msgpack(payload: bytes | memoryview, *, limits: DecodeLimits = DEFAULT_LIMITS) -> messages.GridMap:
    """The validated GridMap model; ``.arrays()`` gives the layers as numpy views."""
    return messages.validate(messages.GridMap, unpack(payload, limits=limits))  # type: ignore[return-value]


def decode_tile_msgpack(payload: bytes | memoryview, *, limits: DecodeLimits = DEFAULT_LIMITS) -> messages.Tile:
    """The validated Tile model; ``.array.to_numpy()`` gives the cells."""
    return messages.validate(messages.Tile, unpack(payload, limits=limits))  # type: ignore[return-value]


def grid_map_arrays(gridmap: messages.GridMap) -> dict[str, np.ndarray]:
    """Layer name -> read-only ``(rows, cols)`` numpy view of a decoded GridMap."""
    return gridmap.arrays()


def encode_status_msgpack(status: messages.Status | Mapping[str, Any]) -> bytes:
    """A Status message: the model, or its fields by their wire names, validated against it (1 Hz:
    cost does not matter). ``WireError`` when a field breaks the model (a counter name that is not
    snake_case, a negative age)."""
    if not isinstance(status, messages.Status):
        status = messages.validate(messages.Status, {"schema": messages.STATUS_SCHEMA, **status})  # type: ignore[assignment]
    return _dump(status)  # type: ignore[arg-type]


def map_summary(origin_m: tuple[float, float], shape: tuple[int, int], seq: int) -> dict[str, Any]:
    """The ``map`` field of a Status: where the window is."""
    return {"origin": {"x": float(origin_m[0]), "y": float(origin_m[1])},
            "shape": [int(shape[0]), int(shape[1])], "seq": int(seq)}


def decode_status_msgpack(payload: bytes | memoryview, *, limits: DecodeLimits = DEFAULT_LIMITS) -> messages.Status:
    return messages.validate(messages.Status, unpack(payload, limits=limits))  # type: ignore[return-value]
