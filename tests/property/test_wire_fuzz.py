"""Property tests of the decoders: only WireError escapes, and valid messages round-trip exactly."""

from __future__ import annotations

import math

import msgpack
import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from slopemap.core.layers import ALL, DTYPE
from slopemap.core import tiles
from slopemap.core.pose import Pose
from slopemap.core.snapshot import MapSnapshot
from slopemap.wire import (
    PointLayout,
    WireError,
    decode_cloud,
    decode_grid_map_msgpack,
    decode_pose,
    decode_tile_msgpack,
    encode_cloud_cdr,
    encode_cloud_msgpack,
    encode_grid_map_msgpack,
    encode_odometry_cdr,
    encode_pose_cdr,
    encode_pose_msgpack,
    encode_tiles_msgpack,
    read_points,
)

rng = np.random.default_rng(7)
XYZ = rng.normal(size=(6, 3)).astype(np.float32)
ROUGH = rng.random(6).astype(np.float32)
POSE = Pose(1_000_000_123, (1.0, 2.0, 3.0), (0.0, 0.0, 0.6, 0.8))
VALID = [
    encode_cloud_msgpack(XYZ, ROUGH, 5, "lidar"),
    encode_cloud_cdr(XYZ, ROUGH, 5, "lidar"),
    encode_cloud_cdr(XYZ.astype(np.float64), None, 5, "lidar", little_endian=False),
    encode_pose_msgpack(POSE, "map"),
    encode_pose_cdr(POSE, "map"),
    encode_odometry_cdr(POSE, "map"),
]


def decode_all(payload: bytes, encoding: str | None = None) -> None:
    """Every decoder on ``payload``; anything but a WireError fails the test."""
    for decode in (decode_cloud, decode_pose):
        try:
            decode(payload, encoding)
        except WireError as exc:
            assert exc.reason and exc.reason.replace("_", "").isalnum() and exc.reason == exc.reason.lower()
    for decode in (decode_grid_map_msgpack, decode_tile_msgpack):
        try:
            decode(payload)
        except WireError:
            pass


@given(st.binary(max_size=300), st.sampled_from([None, "application/msgpack", "application/cdr", "zenoh/bytes"]))
def test_random_bytes_raise_only_wire_errors(payload, encoding):
    decode_all(payload, encoding)


@given(st.sampled_from([b"\x00\x01\x00\x00", b"\x00\x00\x00\x00", b"\x8a", b"\xde\x00\x10"]), st.binary(max_size=300))
def test_random_bodies_behind_valid_headers_raise_only_wire_errors(head, body):
    decode_all(head + body)


@st.composite
def mutated(draw):
    payload = bytearray(draw(st.sampled_from(VALID)))
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["flip", "set", "truncate", "insert", "delete"]))
        if not payload:
            break
        i = draw(st.integers(0, len(payload) - 1))
        if kind == "flip":
            payload[i] ^= 1 << draw(st.integers(0, 7))
        elif kind == "set":
            payload[i] = draw(st.sampled_from([0x00, 0xFF, 0x7F, 0x80, 0xC1, 0xDF]))
        elif kind == "truncate":
            del payload[i:]
        elif kind == "insert":
            payload[i:i] = draw(st.binary(min_size=1, max_size=8))
        else:
            del payload[i:i + draw(st.integers(1, 8))]
    return bytes(payload)


@settings(suppress_health_check=[HealthCheck.too_slow])
@given(mutated())
def test_mutated_messages_raise_only_wire_errors(payload):
    decode_all(payload)


msgpack_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats() | st.text(max_size=8)
    | st.binary(max_size=16),
    lambda children: st.lists(children, max_size=3) | st.dictionaries(st.text(max_size=6), children, max_size=3),
    max_leaves=8,
)


def _paths(obj, prefix=()):
    yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _paths(v, prefix + (i,))


@given(st.data())
def test_structurally_mutated_msgpack_raises_only_wire_errors(data):
    base = msgpack.unpackb(data.draw(st.sampled_from([VALID[0], VALID[3]])), raw=False)
    paths = [p for p in _paths(base) if p]
    path = data.draw(st.sampled_from(paths))
    node = base
    for key in path[:-1]:
        node = node[key]
    if data.draw(st.booleans()):
        node[path[-1]] = data.draw(msgpack_values)
    elif isinstance(node, dict):
        del node[path[-1]]
    else:
        node.pop(path[-1])
    decode_all(msgpack.packb(base, use_bin_type=True))


finite32 = st.floats(width=32, allow_nan=False, allow_infinity=False)


@given(hnp.arrays(np.float32, st.tuples(st.integers(0, 40), st.just(3)), elements=finite32),
       st.booleans(), st.sampled_from(["msgpack", "cdr", "cdr_be"]), st.integers(0, 2**31 - 1),
       st.integers(0, 10**9 - 1), st.text(max_size=20))
def test_clouds_round_trip_exactly(xyz, with_rough, how, sec, nanosec, frame):
    rough = (np.arange(len(xyz), dtype=np.float32) / 7) if with_rough else None
    stamp = sec * 10**9 + nanosec
    if how == "msgpack":
        payload = encode_cloud_msgpack(xyz, rough, stamp, frame)
    else:
        payload = encode_cloud_cdr(xyz, rough, stamp, frame, little_endian=how == "cdr")
    cloud = decode_cloud(payload)
    assert (cloud.stamp_ns, cloud.frame_id) == (stamp, frame)
    np.testing.assert_array_equal(cloud.xyz, xyz)
    assert cloud.xyz.dtype == np.float32
    if rough is None:
        assert cloud.roughness is None
    else:
        np.testing.assert_array_equal(cloud.roughness, rough)


@st.composite
def layouts(draw):
    n_rows = draw(st.integers(1, 4))
    width = draw(st.integers(0, 6))
    names = draw(st.permutations(["x", "y", "z", "roughness", "pad"]))
    types = {k: draw(st.sampled_from(["f4", "f8"])) for k in ("x", "y", "z")}
    types["roughness"] = draw(st.sampled_from(["f4", "f8", "u1", "i2", "u4"]))
    types["pad"] = "u1"
    big = draw(st.booleans())
    row_pad = draw(st.integers(0, 9))
    offsets, off = {}, 0
    for k in names:
        offsets[k] = off
        off += np.dtype(types[k]).itemsize + draw(st.integers(0, 3))
    point_step = off
    bo = ">" if big else "<"
    dt = np.dtype({"names": names, "formats": [bo + types[k] for k in names],
                   "offsets": [offsets[k] for k in names], "itemsize": point_step})
    n = n_rows * width
    xyz = draw(hnp.arrays(np.float32, (n, 3), elements=finite32))
    rough = np.arange(n) % 100
    row_step = width * point_step + row_pad
    data = bytearray(draw(st.binary(min_size=n_rows * row_step, max_size=n_rows * row_step)))  # junk padding
    for r in range(n_rows):
        view = np.ndarray((width,), dtype=dt, buffer=data, offset=r * row_step)
        for i, a in enumerate("xyz"):
            view[a] = xyz[r * width:(r + 1) * width, i]
        view["roughness"] = rough[r * width:(r + 1) * width]
    codes = {"f4": 7, "f8": 8, "u1": 2, "i2": 3, "u4": 6}
    fields = [(k, offsets[k], codes[types[k]], 1) for k in names]
    return dict(fields=fields, point_step=point_step, row_step=row_step, height=n_rows, width=width,
                is_bigendian=big, data=bytes(data)), xyz, rough, types


@given(layouts())
def test_any_layout_reads_back_exactly(case):
    lay, xyz, rough, types = case
    out, r = read_points(PointLayout(**lay))
    assert out.shape == xyz.shape
    assert out.dtype == (np.float64 if "f8" in (types["x"], types["y"], types["z"]) else np.float32)
    np.testing.assert_array_equal(out, xyz.astype(out.dtype))
    np.testing.assert_array_equal(r, rough)


quaternions = st.tuples(*[st.floats(-1, 1)] * 4).filter(lambda q: math.sqrt(sum(c * c for c in q)) > 0.1).map(
    lambda q: tuple(c / math.sqrt(sum(v * v for v in q)) for c in q))
coords = st.floats(-1e6, 1e6, allow_nan=False)


@given(st.integers(0, (2**31 - 1) * 10**9), st.tuples(coords, coords, coords), quaternions,
       st.sampled_from([encode_pose_msgpack, encode_pose_cdr, encode_odometry_cdr]))
def test_poses_round_trip_exactly(stamp, position, q, encode):
    assume(abs(math.sqrt(sum(c * c for c in q)) - 1.0) <= 1e-9)
    pose = Pose(stamp, position, q)
    assert decode_pose(encode(pose, "odom")) == ("odom", pose)


@settings(max_examples=25)
@given(st.integers(1, 20), st.integers(1, 20), st.integers(-40, 40), st.integers(-40, 40), st.integers(1, 9),
       st.integers(0, 2**32))
def test_tiles_and_gridmap_round_trip(rows, cols, ox, oy, tile_size, seed):
    r = np.random.default_rng(seed)
    layers = {}
    for name in ALL:
        dt = DTYPE[name]
        layers[name] = (r.normal(size=(rows, cols)) if dt == np.float32 else r.integers(-1, 256, (rows, cols))).astype(dt)
    snap = MapSnapshot(1, 2, 0.2, ox, oy, Pose(0, (0.0, 0.0, 0.0)), layers)
    for key, payload in encode_tiles_msgpack(snap, None, tile_size, "map"):
        name, tx, ty = key.split("/")
        tile = decode_tile_msgpack(payload)
        assert (tile.layer, tile.tx, tile.ty) == (name, int(tx), int(ty))
        np.testing.assert_array_equal(tile.array.to_numpy(), tiles.extract_tile(snap, name, int(tx), int(ty), tile_size))
    arrays = decode_grid_map_msgpack(encode_grid_map_msgpack(snap, None, "map")).arrays()
    for name, a in layers.items():
        np.testing.assert_array_equal(arrays[name], a)
