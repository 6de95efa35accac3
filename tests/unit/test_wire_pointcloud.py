"""The PointCloud2 field reader, through both the msgpack and the CDR paths."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest

from slopemap.wire import DecodeLimits, PointLayout, WireError, decode_cloud, read_points
from slopemap.wire.cdr import TYPESTORE

T = TYPESTORE.types
CODES = {"f4": 7, "f8": 8, "i1": 1, "u1": 2, "i2": 3, "u2": 4, "i4": 5, "u4": 6}


def layout(xyz, roughness=None, *, order=("x", "y", "z", "roughness"), types=None, gap=0, tail=0,
           height=1, row_pad=0, bigendian=False, rname="roughness"):
    """A PointCloud2 layout of ``xyz`` with fields in ``order``, ``gap`` bytes between fields,
    ``tail`` bytes at the end of a point, rows padded by ``row_pad`` bytes."""
    types = {"x": "f4", "y": "f4", "z": "f4", "roughness": "f4", **(types or {})}
    bo = ">" if bigendian else "<"
    names = [n for n in order if n != "roughness" or roughness is not None]
    offsets, off = {}, 0
    for n in names:
        offsets[n] = off
        off += np.dtype(types[n]).itemsize + gap
    point_step = off + tail
    n_pts = len(xyz)
    assert n_pts % height == 0
    width = n_pts // height
    row_step = width * point_step + row_pad
    data = np.zeros(height * row_step, np.uint8)
    dt = np.dtype({"names": names, "formats": [bo + types[n] for n in names],
                   "offsets": [offsets[n] for n in names], "itemsize": point_step})
    for row in range(height):
        view = np.ndarray((width,), dtype=dt, buffer=data, offset=row * row_step)
        sl = slice(row * width, (row + 1) * width)
        for i, axis in enumerate("xyz"):
            view[axis] = xyz[sl, i]
        if roughness is not None:
            view["roughness"] = roughness[sl]
    fields = [{"name": rname if n == "roughness" else n, "offset": offsets[n], "datatype": CODES[types[n]],
               "count": 1} for n in names]
    return {"height": height, "width": width, "fields": fields, "is_bigendian": bigendian,
            "point_step": point_step, "row_step": row_step, "data": data.tobytes(), "is_dense": True}


def as_msgpack(lay, stamp=(12, 345), frame="lidar"):
    return msgpack.packb({"schema": "slopemap.GroundCloud/1",
                          "header": {"stamp": {"sec": stamp[0], "nanosec": stamp[1]}, "frame_id": frame},
                          **lay}, use_bin_type=True)


def as_cdr(lay, stamp=(12, 345), frame="lidar", little_endian=True):
    msg = T["sensor_msgs/msg/PointCloud2"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=stamp[0], nanosec=stamp[1]),
                                        frame_id=frame),
        height=lay["height"], width=lay["width"],
        fields=[T["sensor_msgs/msg/PointField"](**f) for f in lay["fields"]],
        is_bigendian=lay["is_bigendian"], point_step=lay["point_step"], row_step=lay["row_step"],
        data=np.frombuffer(lay["data"], np.uint8), is_dense=lay["is_dense"])
    return bytes(TYPESTORE.serialize_cdr(msg, "sensor_msgs/msg/PointCloud2", little_endian=little_endian))


ENCODERS = {"msgpack": as_msgpack, "cdr": as_cdr, "cdr_be": lambda lay: as_cdr(lay, little_endian=False)}


@pytest.fixture(params=list(ENCODERS))
def encode(request):
    return ENCODERS[request.param]


def points(n=24, seed=1):
    rng = np.random.default_rng(seed)
    return rng.normal(scale=10, size=(n, 3)).astype(np.float32), rng.random(n).astype(np.float32)


LAYOUTS = {
    "plain": {},
    "reordered": {"order": ("roughness", "z", "x", "y")},
    "gaps_and_tail": {"gap": 3, "tail": 5},
    "float64": {"types": {"x": "f8", "y": "f8", "z": "f8", "roughness": "f8"}},
    "mixed_types": {"types": {"y": "f8", "roughness": "u1"}},
    "bigendian": {"bigendian": True},
    "organised": {"height": 4},
    "row_padding": {"height": 3, "row_pad": 7},
    "everything": {"order": ("z", "roughness", "y", "x"), "gap": 1, "height": 2, "row_pad": 3, "bigendian": True,
                   "types": {"x": "f8"}},
}


@pytest.mark.parametrize("name", list(LAYOUTS))
def test_layouts_read_back_exactly(name, encode):
    xyz, rough = points()
    kw = LAYOUTS[name]
    if kw.get("types", {}).get("roughness") == "u1":
        rough = np.round(rough * 200).astype(np.float32)
    cloud = decode_cloud(encode(layout(xyz, rough, **kw)))
    assert cloud.stamp_ns == 12 * 10**9 + 345 and cloud.frame_id == "lidar"
    assert cloud.xyz.shape == (24, 3)
    wants64 = "f8" in {kw.get("types", {}).get(a) for a in "xyz"}
    assert cloud.xyz.dtype == (np.float64 if wants64 else np.float32)
    np.testing.assert_array_equal(cloud.xyz, xyz.astype(cloud.xyz.dtype))
    assert cloud.roughness is not None and cloud.roughness.shape == (24,)
    np.testing.assert_array_equal(cloud.roughness, rough)


def test_adjacent_native_xyz_is_a_view_not_a_copy():
    xyz, rough = points()
    lay = layout(xyz, rough)
    out, r = read_points(PointLayout(**{k: lay[k] for k in ("fields", "point_step", "row_step", "height", "width",
                                                             "is_bigendian", "data")}))
    assert not out.flags.owndata and not out.flags.writeable  # a view on the payload bytes
    np.testing.assert_array_equal(out, xyz)


def test_missing_roughness_gives_none(encode):
    xyz, _ = points()
    cloud = decode_cloud(encode(layout(xyz, None)))
    assert cloud.roughness is None
    np.testing.assert_array_equal(cloud.xyz, xyz)


def test_roughness_field_name_is_configurable(encode):
    xyz, rough = points()
    payload = encode(layout(xyz, rough, rname="rough"))
    assert decode_cloud(payload).roughness is None  # default name not present
    np.testing.assert_array_equal(decode_cloud(payload, roughness_field="rough").roughness, rough)


def test_empty_cloud(encode):
    cloud = decode_cloud(encode(layout(np.zeros((0, 3), np.float32), np.zeros(0, np.float32))))
    assert cloud.xyz.shape == (0, 3) and cloud.roughness.shape == (0,)


def _bad(lay, change):
    lay = {**lay, "fields": [dict(f) for f in lay["fields"]]}
    change(lay)
    return lay


def _field(lay, name):
    return next(f for f in lay["fields"] if f["name"] == name)


BAD = {
    "count_2": (lambda lay: _field(lay, "x").update(count=2), "bad_count"),
    "count_0": (lambda lay: _field(lay, "y").update(count=0), "bad_count"),
    "roughness_count": (lambda lay: _field(lay, "roughness").update(count=3), "bad_count"),
    "x_int": (lambda lay: _field(lay, "x").update(datatype=5), "bad_datatype"),
    "offset_past_point": (lambda lay: _field(lay, "z").update(offset=lay["point_step"] - 2), "bad_field"),
    "no_z": (lambda lay: lay["fields"].remove(_field(lay, "z")), "missing_field"),
    "twice_x": (lambda lay: lay["fields"].append(dict(_field(lay, "x"))), "bad_field"),
    "point_step_lies": (lambda lay: lay.update(point_step=lay["point_step"] + 4), "bad_row_step"),
    "row_step_lies": (lambda lay: lay.update(row_step=lay["row_step"] + 16), "bad_data_length"),
    "row_step_short": (lambda lay: lay.update(row_step=lay["row_step"] - 1), "bad_row_step"),
    "width_lies": (lambda lay: lay.update(width=lay["width"] + 1), "bad_row_step"),
    "height_lies": (lambda lay: lay.update(height=2), "bad_data_length"),
    "data_short": (lambda lay: lay.update(data=lay["data"][:-1]), "bad_data_length"),
    "point_step_zero": (lambda lay: lay.update(point_step=0, row_step=0), "bad_point_step"),
}


@pytest.mark.parametrize("name", list(BAD))
def test_lying_layouts_are_rejected_with_a_reason(name, encode):
    xyz, rough = points()
    change, reason = BAD[name]
    with pytest.raises(WireError) as exc:
        decode_cloud(encode(_bad(layout(xyz, rough), change)))
    assert exc.value.reason == reason, exc.value


def test_unknown_datatype_is_rejected():
    xyz, rough = points()
    lay = _bad(layout(xyz, rough), lambda lay: lay["fields"].append(
        {"name": "intensity", "offset": 0, "datatype": 9, "count": 1}))
    with pytest.raises(WireError) as exc:
        decode_cloud(as_cdr(lay))
    assert exc.value.reason == "bad_datatype"
    with pytest.raises(WireError) as exc:  # the model refuses it too
        decode_cloud(as_msgpack(lay))
    assert exc.value.reason == "bad_field" and "datatype" in str(exc.value)


def test_too_many_points_is_checked_before_the_data(encode):
    xyz, rough = points()
    lay = _bad(layout(xyz, rough), lambda lay: lay.update(width=10**9, height=10**3))
    with pytest.raises(WireError) as exc:
        decode_cloud(encode(lay))
    assert exc.value.reason == "too_many_points"
    with pytest.raises(WireError) as exc:
        decode_cloud(encode(layout(xyz, rough)), limits=DecodeLimits(max_points=23))
    assert exc.value.reason == "too_many_points"
    decode_cloud(encode(layout(xyz, rough)), limits=DecodeLimits(max_points=24))


def test_payload_limit_is_checked_first(encode):
    xyz, rough = points()
    payload = encode(layout(xyz, rough))
    with pytest.raises(WireError) as exc:
        decode_cloud(payload, limits=DecodeLimits(max_payload_bytes=len(payload) - 1))
    assert exc.value.reason == "too_large"


def test_extra_unused_fields_are_ignored(encode):
    xyz, rough = points()
    lay = _bad(layout(xyz, rough, tail=8), lambda lay: lay["fields"].extend([
        {"name": "intensity", "offset": 16, "datatype": 2, "count": 1},
        {"name": "normal", "offset": 17, "datatype": 1, "count": 3}]))
    np.testing.assert_array_equal(decode_cloud(encode(lay)).xyz, xyz)


def test_nan_points_pass_through_for_the_core_to_count():
    xyz, rough = points()
    xyz[3] = np.nan
    cloud = decode_cloud(as_cdr(layout(xyz, rough)))
    assert np.isnan(cloud.xyz[3]).all() and np.isfinite(cloud.xyz[4]).all()


def test_memoryview_payloads_decode(encode):
    xyz, rough = points()
    payload = encode(layout(xyz, rough))
    cloud = decode_cloud(memoryview(payload))
    np.testing.assert_array_equal(cloud.xyz, xyz)
    np.testing.assert_array_equal(cloud.roughness, rough)


def test_a_cdr_payload_of_bytes_decodes_to_read_only_views_of_those_bytes_not_of_a_copy():
    xyz, rough = points()
    payload = as_cdr(layout(xyz, rough))
    cloud = decode_cloud(payload)
    assert np.shares_memory(cloud.xyz, np.frombuffer(payload, np.uint8)) and not cloud.xyz.flags.writeable
    np.testing.assert_array_equal(cloud.xyz, xyz)
