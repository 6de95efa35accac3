"""The one PointCloud2 field reader, shared by the msgpack and the CDR paths.

The points are read in place through a numpy structured dtype (names, formats, offsets,
``itemsize = point_step``) laid over the payload buffer: no Python code runs per point. When x, y
and z are adjacent fields of one native float type in unpadded rows, ``xyz`` is a strided view on
the payload (no copy at all); otherwise it is one vectorised copy.
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Iterable
from typing import Any

import numpy as np

from slopemap.wire.errors import DEFAULT_LIMITS, DecodeLimits, WireError
from slopemap.wire.messages import POINTFIELD_DTYPES

FLOAT32 = 7
FLOAT64 = 8
XYZ_DATATYPES = (FLOAT32, FLOAT64)
_NATIVE_BIG = sys.byteorder == "big"


def _field_tuple(f: Any) -> tuple[str, int, int, int]:
    if isinstance(f, tuple):
        name, offset, datatype, count = f
    elif isinstance(f, dict):
        name, offset, datatype, count = f["name"], f["offset"], f["datatype"], f["count"]
    else:
        name, offset, datatype, count = f.name, f.offset, f.datatype, f.count
    return str(name), int(offset), int(datatype), int(count)


@dataclasses.dataclass(frozen=True)
class PointLayout:
    """The points of a sensor_msgs/PointCloud2 (or a GroundCloud): their layout and their bytes.

    Attributes:
        fields: PointField-like objects (``name, offset, datatype, count`` attributes), dicts or tuples.
        point_step, row_step, height, width, is_bigendian: as in sensor_msgs/PointCloud2.
        data: the point bytes, ``height * row_step`` long.
    """

    fields: Iterable[Any]
    point_step: int
    row_step: int
    height: int
    width: int
    is_bigendian: bool
    data: bytes | memoryview | np.ndarray

    @classmethod
    def of(cls, msg: Any) -> PointLayout:
        """The layout of a decoded cloud message: anything with PointCloud2's attributes."""
        return cls(msg.fields, msg.point_step, msg.row_step, msg.height, msg.width, bool(msg.is_bigendian),
                   msg.data)


def read_points(layout: PointLayout, *, roughness_field: str | None = "roughness",
                limits: DecodeLimits = DEFAULT_LIMITS) -> tuple[np.ndarray, np.ndarray | None]:
    """Points of a PointCloud2 layout as ``(xyz, roughness)``.

    Args:
        layout: the fields, the steps and shape, the byte order and the bytes.
        roughness_field: name of the optional roughness field; None to ignore roughness.
        limits: ``max_points`` is checked first, before anything else is looked at.

    Returns:
        ``xyz`` ``(N, 3)`` float32 (all three fields FLOAT32) or float64, and ``roughness`` ``(N,)``
        float32 or float64 (float32 for integer fields), or None when the cloud has no such field.
        Arrays may be read-only views on ``data``.

    Raises:
        WireError: ``too_many_points``, ``bad_point_step``, ``bad_row_step``, ``bad_data_length``,
            ``missing_field``, ``bad_field``, ``bad_count``, ``bad_datatype``.
    """
    fields, is_bigendian, data = layout.fields, layout.is_bigendian, layout.data
    height, width, point_step, row_step = layout.height, layout.width, layout.point_step, layout.row_step
    n = limits.check_points(height, width)
    height, width, point_step, row_step = int(height), int(width), int(point_step), int(row_step)
    if n and point_step <= 0:
        raise WireError("bad_point_step", f"point_step is {point_step} for {n} points", field="point_step")
    if row_step < width * point_step:
        raise WireError("bad_row_step", f"row_step {row_step} < width*point_step = {width}*{point_step}",
                        field="row_step")
    size = len(data) if not isinstance(data, np.ndarray) else data.nbytes
    if size != row_step * height:
        raise WireError("bad_data_length", f"data is {size} bytes, height*row_step = {height}*{row_step} = "
                        f"{height * row_step}", field="data")

    by_name: dict[str, tuple[int, int, int]] = {}
    wanted = {"x", "y", "z"} | ({roughness_field} if roughness_field else set())
    for i, f in enumerate(fields):
        name, offset, datatype, count = _field_tuple(f)
        if datatype not in POINTFIELD_DTYPES:
            raise WireError("bad_datatype", f"fields[{i}] ({name!r}) has unknown datatype {datatype}",
                            field=f"fields.{i}.datatype")
        if name not in wanted:
            continue
        if name in by_name:
            raise WireError("bad_field", f"field {name!r} appears twice", field=f"fields.{i}.name")
        if count != 1:
            raise WireError("bad_count", f"field {name!r} has count {count}, only 1 is supported",
                            field=f"fields.{i}.count")
        if name in ("x", "y", "z") and datatype not in XYZ_DATATYPES:
            raise WireError("bad_datatype", f"field {name!r} has datatype {datatype}; x, y, z must be "
                            "FLOAT32 (7) or FLOAT64 (8)", field=f"fields.{i}.datatype")
        itemsize = int(POINTFIELD_DTYPES[datatype][1])
        if offset + itemsize > point_step:
            raise WireError("bad_field", f"field {name!r} at offset {offset} ({itemsize} bytes) overruns "
                            f"point_step {point_step}", field=f"fields.{i}.offset")
        by_name[name] = (offset, datatype, itemsize)
    for axis in ("x", "y", "z"):
        if axis not in by_name:
            raise WireError("missing_field", f"no field {axis!r} in the cloud", field="fields")
    has_r = roughness_field is not None and roughness_field in by_name

    xyz_float64 = any(by_name[a][1] == FLOAT64 for a in ("x", "y", "z"))
    out_dtype = np.dtype(np.float64 if xyz_float64 else np.float32)
    if n == 0:
        return np.empty((0, 3), out_dtype), (np.empty(0, np.float32) if has_r else None)

    order = ">" if is_bigendian else "<"
    names = ["x", "y", "z"] + ([roughness_field] if has_r else [])
    try:
        dtype = np.dtype({
            "names": names,
            "formats": [order + POINTFIELD_DTYPES[by_name[k][1]] for k in names],
            "offsets": [by_name[k][0] for k in names],
            "itemsize": point_step,
        })
    except (ValueError, TypeError) as exc:  # e.g. overlapping fields numpy refuses
        raise WireError("bad_field", f"point layout not representable: {exc}", field="fields") from None

    buffer = data if not isinstance(data, np.ndarray) else data.reshape(-1).view(np.uint8)
    packed = row_step == width * point_step or height == 1
    if packed:
        points = np.ndarray(shape=(n,), dtype=dtype, buffer=buffer, offset=0, strides=(point_step,))
    else:
        points = np.ndarray(shape=(height, width), dtype=dtype, buffer=buffer, offset=0,
                            strides=(row_step, point_step))

    (xo, xt, xs), (yo, yt, _), (zo, zt, _) = by_name["x"], by_name["y"], by_name["z"]
    native = is_bigendian == _NATIVE_BIG
    if packed and native and xt == yt == zt and yo == xo + xs and zo == yo + xs:
        # x, y, z adjacent and native: a strided (N, 3) view, no copy.
        xyz = np.ndarray(shape=(n, 3), dtype=out_dtype, buffer=buffer, offset=xo, strides=(point_step, xs))
    else:
        xyz = np.empty(points.shape + (3,), dtype=out_dtype)
        xyz[..., 0] = points["x"]
        xyz[..., 1] = points["y"]
        xyz[..., 2] = points["z"]
        xyz = xyz.reshape(n, 3)

    roughness = None
    if has_r:
        r = points[roughness_field].reshape(n)
        rtype = by_name[roughness_field][1]
        target = np.dtype(np.float64 if rtype == FLOAT64 else np.float32)
        roughness = r if (rtype in XYZ_DATATYPES and native) else r.astype(target)
        if roughness.dtype != target:  # a view whose dtype says '<f4' on a little-endian host: normalise
            roughness = roughness.astype(target)
    return xyz, roughness


def pack_points(xyz: np.ndarray, roughness: np.ndarray | None, *,
                roughness_field: str = "roughness") -> tuple[list[dict[str, Any]], int, bytes]:
    """``(fields, point_step, data)`` of packed little-endian points: x, y, z as FLOAT32 (FLOAT64 when
    ``xyz`` is float64), then ``roughness_field`` FLOAT32 when ``roughness`` is given."""
    xyz = np.asarray(xyz)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise ValueError(f"xyz must be (N, 3), got {xyz.shape}")
    ftype, code, size = ("<f8", 8, 8) if xyz.dtype == np.float64 else ("<f4", 7, 4)
    names, formats = ["x", "y", "z"], [ftype] * 3
    if roughness is not None:
        roughness = np.asarray(roughness)
        if roughness.shape != (len(xyz),):
            raise ValueError(f"roughness must be ({len(xyz)},), got {roughness.shape}")
        names.append(roughness_field)
        formats.append("<f4")
    dtype = np.dtype({"names": names, "formats": formats})
    points = np.empty(len(xyz), dtype=dtype)
    points["x"], points["y"], points["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    if roughness is not None:
        points[roughness_field] = roughness
    fields = [{"name": n, "offset": i * size, "datatype": code if i < 3 else 7, "count": 1}
              for i, n in enumerate(names)]
    return fields, dtype.itemsize, points.tobytes()


#: Per-point time fields of LiDAR drivers, in the order they are looked for: ``t`` (Ouster: uint32
#: ns from the stamp), ``time`` (Velodyne: float32 s from the stamp), ``timestamp`` (Hesai, Robosense:
#: float64 s, absolute), ``time_stamp``, ``offset_time`` (Livox: uint32 ns from the stamp).
TIME_FIELDS = ("t", "time", "timestamp", "time_stamp", "offset_time")
#: A float time above this many seconds is absolute (seconds since the epoch), not from the stamp.
_ABSOLUTE_S = 1e6


def read_point_times(layout: PointLayout, stamp_ns: int) -> tuple[str, np.ndarray] | None:
    """Each point's time from the cloud's stamp, if the cloud carries a per-point time field.

    Integer fields are nanoseconds, float fields seconds; a float time past 1e6 s is absolute and
    the stamp is taken off it. Call after :func:`read_points` has checked the layout.

    Returns:
        ``(field name, time_s)``: float32 ``(N,)`` s from ``stamp_ns`` (NaN where not finite), or
        None when the cloud has no such field of count 1.
    """
    fields = {name: (offset, datatype, count) for name, offset, datatype, count in map(_field_tuple, layout.fields)}
    name = next((f for f in TIME_FIELDS if f in fields and fields[f][2] == 1), None)
    if name is None:
        return None
    offset, datatype, _ = fields[name]
    n = int(layout.height) * int(layout.width)
    code = POINTFIELD_DTYPES[datatype]
    dtype = np.dtype(("<" if not layout.is_bigendian else ">") + code)
    if n == 0:
        return name, np.empty(0, np.float32)
    data = layout.data if not isinstance(layout.data, np.ndarray) else layout.data.reshape(-1).view(np.uint8)
    height, width = int(layout.height), int(layout.width)
    point_step, row_step = int(layout.point_step), int(layout.row_step)
    raw = np.ndarray(shape=(height, width), dtype=dtype, buffer=data, offset=offset,
                     strides=(row_step, point_step)).reshape(n)
    if dtype.kind in "iu":
        return name, (raw.astype(np.float64) * 1e-9).astype(np.float32)
    values = raw.astype(np.float64)
    finite = np.isfinite(values)
    if finite.any() and np.median(values[finite]) > _ABSOLUTE_S:
        values = values - stamp_ns * 1e-9
    return name, values.astype(np.float32)
