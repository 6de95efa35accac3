"""Cloud sources: one latest-only slot each, served in turn (the oldest stamp first among those
never served), drops counted per source; the configured sources resolved (one on keys.cloud by default, a wildcard per key); a
cloud's stamp read without decoding it."""

from __future__ import annotations

import numpy as np
import pytest

from slopemap import wire
from slopemap.config import ConfigError, load
from slopemap.pipeline import SourceSlots, sources_of


def test_the_oldest_stamped_cloud_is_taken_first_whichever_source_sent_it():
    slots = SourceSlots()
    slots.put("front", "f1", 300)
    slots.put("rear", "r1", 100)
    slots.put("side", "s1", 200)
    assert [slots.take(0)[0] for _ in range(3)] == ["rear", "side", "front"]
    assert slots.take(0.01) is None


def test_under_overload_two_sensors_firing_together_are_served_in_turn():
    # The worker takes one cloud per period while both sensors send one: rear, stamped 1 us after
    # front, would lose every tie for the oldest stamp and never be mapped.
    slots = SourceSlots()
    served = []
    for k in range(6):
        slots.put("front", f"f{k}", k * 100_000_000)
        slots.put("rear", f"r{k}", k * 100_000_000 + 1_000)
        served.append(slots.take(0)[0])
    assert served.count("front") == served.count("rear") == 3
    assert slots.counts() == {"front": (6, 2), "rear": (6, 3)}


def test_a_newer_cloud_replaces_only_its_own_sources_waiting_one():
    slots = SourceSlots()
    slots.put("front", "f1", 100)
    slots.put("rear", "r1", 150)
    assert slots.put("front", "f2", 200) is True  # f1 dropped, r1 untouched
    slots.refuse("rear")
    assert slots.take(0) == ("rear", "r1") and slots.take(0) == ("front", "f2")
    assert slots.counts() == {"front": (2, 1), "rear": (2, 0)}
    assert slots.totals() == (4, 1)


def test_by_default_one_source_on_keys_cloud():
    (only,) = sources_of(load(flags={"keys.ns": "truck"}).config)
    assert only.key == only.name == "truck/ground_cloud" and only.kind == "ground" and not only.wildcard


def test_configured_sources_resolve_their_keys_and_a_wildcard_names_each_key():
    cfg = load(flags={"keys.ns": "truck", "input.clouds": [
        {"key": "{ns}/lidar/front", "name": "front", "frame": "front_lidar",
         "extrinsic": {"translation": [2.0, 0.0, 1.5]}},
        {"key": "{ns}/side/*"}, {"key": "{ns}/mast/*", "name": "mast"}]}).config
    front, side, mast = sources_of(cfg)
    assert (front.name, front.key, front.frame) == ("front", "truck/lidar/front", "front_lidar")
    assert front.extrinsic.position == (2.0, 0.0, 1.5)
    assert side.wildcard and side.for_key("truck/side/left").name == "truck/side/left"
    assert mast.for_key("truck/mast/top").name == "mast:truck/mast/top"
    assert not front.wildcard and front.for_key("whatever") is front


def test_bad_sources_are_refused_naming_the_key():
    with pytest.raises(ConfigError, match="input.clouds: two sources"):
        load(flags={"input.clouds": [{"key": "a/b"}, {"key": "a/b"}]})
    with pytest.raises(ConfigError, match="key"):
        load(flags={"input.clouds": [{"key": "/leading/slash"}]})
    with pytest.raises(ConfigError, match="kind"):
        load(flags={"input.clouds": [{"key": "a", "kind": "lidar"}]})


@pytest.mark.parametrize("encode", [wire.encode_cloud_msgpack, wire.encode_cloud_cdr])
def test_a_clouds_stamp_is_read_without_decoding_its_points(encode):
    payload = encode(np.zeros((1000, 3), np.float32), None, 1_700_000_000_123_456_789, "lidar")
    assert wire.peek_stamp_ns(payload) == 1_700_000_000_123_456_789


@pytest.mark.parametrize("payload", [b"", b"\xff\xfe", b"\x81\xa1a\x01", b"\x00\x01\x00\x00\x01"])
def test_an_unreadable_stamp_is_none_not_an_error(payload):
    assert wire.peek_stamp_ns(payload) is None


def test_the_stamp_is_peeked_also_when_the_header_comes_after_a_large_field():
    import msgpack

    late = msgpack.packb({"points": b"\0" * 100_000, "header": {"stamp": {"sec": 1, "nanosec": 2}, "frame_id": "x"}})
    assert wire.peek_stamp_ns(late) == 1_000_000_002
    assert wire.peek_stamp_ns(memoryview(late)) == 1_000_000_002
    assert wire.peek_stamp_ns(msgpack.packb({"points": b"\0" * 100_000})) is None
