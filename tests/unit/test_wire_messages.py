"""msgpack messages: maps out, strict models in, and the checked-in JSON Schemas."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import msgpack
import numpy as np
import pydantic
import pytest

from slopemap.core.layers import ALL, COST, DTYPE, HEIGHT, LETHAL, SLOPE, is_known
from slopemap.core import tiles
from slopemap.core.pose import Pose, yaw_quaternion
from slopemap.core.snapshot import MapSnapshot
from slopemap.wire import (
    GridMap,
    Status,
    Tile,
    WireError,
    decode_grid_map_msgpack,
    decode_pose,
    decode_status_msgpack,
    decode_tile_msgpack,
    detect_format,
    encode_grid_map_msgpack,
    encode_pose_msgpack,
    encode_status_msgpack,
    encode_tile_msgpack,
    encode_tiles_msgpack,
    header,
    map_summary,
)
from slopemap.wire import schemas

SCHEMAS_DIR = Path(__file__).resolve().parents[2] / "schemas"


def snapshot(rows=10, cols=12, origin=(-5, 3), seed=0):
    rng = np.random.default_rng(seed)
    layers = {}
    for name in ALL:
        dt = DTYPE[name]
        a = (rng.normal(size=(rows, cols)) if dt == np.float32 else rng.integers(0, 101, (rows, cols))).astype(dt)
        a.flags.writeable = False
        layers[name] = a
    return MapSnapshot(seq=9, stamp_ns=42_000_000_017, resolution_m=0.25, origin_ix=origin[0], origin_iy=origin[1],
                       vehicle=Pose(0, (1.0, -1.0, 0.0), yaw_quaternion(1.0)), layers=layers)


def test_tile_round_trip_and_anchoring():
    snap = snapshot()
    tile = decode_tile_msgpack(encode_tile_msgpack(snap, SLOPE, -1, 0, 4, "map"))
    assert isinstance(tile, Tile) and tile.schema_ == "slopemap.Tile/1"
    assert (tile.layer, tile.seq, tile.tx, tile.ty, tile.tile_size, tile.resolution) == (SLOPE, 9, -1, 0, 4, 0.25)
    assert (tile.origin.x, tile.origin.y) == (-1.0, 0.0)
    assert tile.header.stamp.sec == 42 and tile.header.stamp.nanosec == 17 and tile.header.frame_id == "map"
    arr = tile.array.to_numpy()
    assert arr.shape == (4, 4) and arr.dtype == np.float32
    # lattice ix -4..-1, iy 0..3; the window starts at iy = 3, so rows 0..2 are unknown
    assert np.isnan(arr[:3]).all()
    np.testing.assert_array_equal(arr[3], snap.layers[SLOPE][0, 1:5])


@pytest.mark.parametrize("origin", [(-5, 3), (0, 0), (8, -8), (-17, 2)])
def test_encode_tiles_covers_the_window_with_encode_tile_bytes(origin):
    snap = snapshot(origin=origin)
    out = encode_tiles_msgpack(snap, None, 8, "map")
    idx = tiles.tile_indices(snap.origin_ix, snap.origin_iy, snap.shape, 8)
    assert [k for k, _ in out] == [f"{n}/{tx}/{ty}" for n in snap.layers for tx, ty in idx]
    for key, payload in out:
        name, tx, ty = key.split("/")
        assert payload == encode_tile_msgpack(snap, name, int(tx), int(ty), 8, "map")
        tile = decode_tile_msgpack(payload)
        np.testing.assert_array_equal(tile.array.to_numpy(),
                                      tiles.extract_tile(snap, name, int(tx), int(ty), 8))


def test_tile_dtypes_and_unknowns_per_layer():
    snap = snapshot()
    for name in (LETHAL, COST, HEIGHT):
        arr = decode_tile_msgpack(encode_tile_msgpack(snap, name, -2, 0, 4, "map")).array.to_numpy()
        assert arr.dtype == DTYPE[name]
        assert not is_known(name, arr[0]).any()  # iy 0..2 lie outside the window


def test_gridmap_round_trip():
    snap = snapshot()
    gm = decode_grid_map_msgpack(encode_grid_map_msgpack(snap, [SLOPE, COST], "map"))
    assert isinstance(gm, GridMap) and gm.seq == 9 and gm.shape == [10, 12] and gm.resolution == 0.25
    assert (gm.origin.x, gm.origin.y) == (-1.25, 0.75)
    assert gm.vehicle.orientation.z == yaw_quaternion(1.0)[2]
    arrays = gm.arrays()
    assert list(arrays) == [SLOPE, COST]
    for name, a in arrays.items():
        assert a.dtype == DTYPE[name] and not a.flags.writeable
        np.testing.assert_array_equal(a, snap.layers[name])
    assert list(decode_grid_map_msgpack(encode_grid_map_msgpack(snap, None, "map")).layers) == list(ALL)
    with pytest.raises(WireError) as exc:
        encode_grid_map_msgpack(snap, ["bogus"], "map")
    assert exc.value.reason == "unknown_layer"


def _status_fields(**fields):
    """A Status by its wire fields, every required one present."""
    return {"header": header(3_000_000_001, "map"), "version": "0.1.0", "uptime_s": 12.5, "counters": {},
            "update_ms": {"last": None, "p50": None, "p95": None, "max": None}, "map": None, "last_error": None,
            **fields}


def test_status_round_trip():
    payload = encode_status_msgpack(_status_fields(
        counters={"clouds_received": 10, "clouds_rejected_truncated": 1},
        update_ms={"last": 20.0, "p50": 18.0, "p95": 25.0, "max": 40.0},
        map=map_summary((-25.0, -25.0), (167, 167), 9), last_error="truncated: x", cloud_age_s=0.05))
    st = decode_status_msgpack(payload)
    assert isinstance(st, Status) and st.counters["clouds_received"] == 10
    assert st.map is not None and st.map.shape == [167, 167] and st.update_ms.p95 == 25.0
    assert st.cloud_age_s == 0.05 and st.pose_age_s is None and st.version
    assert decode_status_msgpack(encode_status_msgpack(st)) == st
    empty = decode_status_msgpack(encode_status_msgpack(_status_fields()))
    assert empty.map is None and empty.update_ms.last is None and empty.last_error is None


def test_a_status_that_breaks_the_model_is_refused_with_the_field():
    with pytest.raises(WireError) as exc:
        encode_status_msgpack(_status_fields(counters={"Bad Name": 1}))
    assert "counters" in str(exc.value)


def _pose_map(**over):
    m = {"schema": "slopemap.Pose/1", "header": {"stamp": {"sec": 1, "nanosec": 2}, "frame_id": "map"},
         "pose": {"position": {"x": 1.0, "y": 2, "z": 3.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}}
    for path, value in over.items():
        node = m
        *parents, leaf = path.split(".")
        for p in parents:
            node = node[p]
        if value is KeyError:
            del node[leaf]
        else:
            node[leaf] = value
    return msgpack.packb(m, use_bin_type=True)


@pytest.mark.parametrize("change, reason", [
    ({"schema": "slopemap.Pose/2"}, "bad_schema"),
    ({"schema": KeyError}, "missing_field"),
    ({"pose.orientation.w": KeyError}, "missing_field"),
    ({"extra": 1}, "unknown_field"),
    ({"pose.position.x": "1.0"}, "bad_field"),
    ({"pose.position.x": True}, "bad_field"),
    ({"pose.position.x": float("inf")}, "non_finite"),
    ({"pose.position.y": float("nan")}, "non_finite"),
    ({"header.stamp.sec": -1}, "bad_stamp"),
    ({"header.stamp.nanosec": 1_000_000_000}, "bad_stamp"),
    ({"header.stamp.sec": 1.5}, "bad_stamp"),
    ({"header.frame_id": 5}, "bad_field"),
    ({"pose.orientation.w": 0.0}, "non_unit_quaternion"),
    ({"pose.orientation.w": 2.0}, "non_unit_quaternion"),
    ({"pose": [1, 2]}, "bad_field"),
])
def test_bad_msgpack_poses(change, reason):
    with pytest.raises(WireError) as exc:
        decode_pose(_pose_map(**change))
    assert exc.value.reason == reason, exc.value
    assert exc.value.field is not None or reason == "non_unit_quaternion"


def test_msgpack_pose_round_trip_and_message_names_the_field():
    pose = Pose(1_700_000_000_000_000_001, (1.25, -3.5, 0.125), yaw_quaternion(2.5))
    assert decode_pose(encode_pose_msgpack(pose, "map")) == ("map", pose)
    with pytest.raises(WireError, match=r"pose\.position\.x"):
        decode_pose(_pose_map(**{"pose.position.x": "1"}))


@pytest.mark.parametrize("payload, reason", [
    (b"", "empty"),
    (b"\x00\x01", "truncated"),
    (b"hello", "unknown_format"),
    (b"\x92\x01\x02", "unknown_format"),  # a msgpack array, not a map
    (b"\x81", "truncated"),
    (b"\x80\x00", "bad_msgpack"),  # trailing byte
    (b"\x81\xa1a", "truncated"),
    (b"\x00\x01\x00\x00\x01", "truncated"),
    (b"\x00\x05\x00\x00" + bytes(40), "unknown_format"),
])
def test_junk_payloads(payload, reason):
    for decode in (decode_pose, lambda p: __import__("slopemap.wire").wire.decode_cloud(p)):
        with pytest.raises(WireError) as exc:
            decode(payload)
        assert exc.value.reason == reason, (payload, exc.value)


def test_wrong_message_type_is_refused():
    with pytest.raises(WireError) as exc:
        decode_pose(encode_grid_map_msgpack(snapshot(), [COST], "map"))
    assert exc.value.reason == "bad_schema"
    with pytest.raises(WireError):
        decode_grid_map_msgpack(msgpack.packb({"schema": "slopemap.GridMap/1"}))


def test_encoding_hint_wins_over_sniffing():
    assert detect_format(b"\x80", "application/msgpack") == "msgpack"
    assert detect_format(b"\x80", "application/cdr;sensor_msgs/msg/PointCloud2") == "cdr"
    assert detect_format(b"\x80", "zenoh/bytes") == "msgpack"
    assert detect_format(b"\x00\x01\x00\x00", None) == "cdr"
    with pytest.raises(WireError):  # a hint of CDR on msgpack bytes: the CDR decoder refuses it
        decode_pose(encode_pose_msgpack(Pose(1, (0.0, 0.0, 0.0)), "map"), "application/cdr")


def test_models_are_frozen_and_strict():
    gm = decode_grid_map_msgpack(encode_grid_map_msgpack(snapshot(), [COST], "map"))
    with pytest.raises(pydantic.ValidationError):
        gm.seq = 3  # type: ignore[misc]
    bad = msgpack.unpackb(encode_grid_map_msgpack(snapshot(), [COST], "map"))
    bad["layers"]["cost"]["data"] = bad["layers"]["cost"]["data"][:-1]
    with pytest.raises(WireError) as exc:
        decode_grid_map_msgpack(msgpack.packb(bad, use_bin_type=True))
    assert exc.value.reason == "bad_data_length"
    bad = msgpack.unpackb(encode_grid_map_msgpack(snapshot(), [COST], "map"))
    bad["layers"]["cost"]["dtype"] = "uint8"
    with pytest.raises(WireError) as exc:
        decode_grid_map_msgpack(msgpack.packb(bad, use_bin_type=True))
    assert exc.value.reason == "bad_dtype"


# --- JSON Schemas -------------------------------------------------------------------------------


def test_checked_in_schemas_match_the_models():
    for name, text in schemas.generate().items():
        path = SCHEMAS_DIR / name
        assert path.is_file(), f"{path} missing: run `slopemap schemas`"
        assert path.read_text(encoding="utf-8") == text, f"{name} drifted from the models: run `slopemap schemas`"
    assert schemas.drifted(SCHEMAS_DIR) == []


def test_schemas_command_writes_and_checks(tmp_path, capsys):
    from slopemap.cli import schemas as command

    parser = argparse.ArgumentParser()
    command.configure(parser)
    assert command.run(parser.parse_args(["--out", str(tmp_path), "--check"])) == 1  # nothing there yet
    assert command.run(parser.parse_args(["--out", str(tmp_path)])) == 0
    assert command.run(parser.parse_args(["--out", str(tmp_path), "--check"])) == 0
    path = tmp_path / "Tile.schema.json"
    path.write_text(path.read_text().replace("tile_size", "tilesize"))
    capsys.readouterr()
    assert command.run(parser.parse_args(["--out", str(tmp_path), "--check"])) == 1
    assert "Tile.schema.json" in capsys.readouterr().err


def test_schema_files_describe_the_contract():
    tile = json.loads((SCHEMAS_DIR / "Tile.schema.json").read_text())
    assert tile["$id"] == "slopemap.Tile/1" and tile["additionalProperties"] is False
    assert set(tile["required"]) >= {"schema", "header", "layer", "seq", "resolution", "tile_size", "tx", "ty",
                                     "origin", "array"}
    cloud = json.loads((SCHEMAS_DIR / "GroundCloud.schema.json").read_text())
    assert cloud["properties"]["data"]["format"] == "binary"
    assert math.isclose(len(cloud["required"]), 10)
