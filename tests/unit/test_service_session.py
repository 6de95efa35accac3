"""The zenoh config built from the ``zenoh`` section: the user's file, then the overrides."""

from __future__ import annotations

import json

import pytest

from slopemap.config import ZenohSection, load
from slopemap.service.session import build_zenoh_config, client_section


def _section(**flags) -> ZenohSection:
    return load(environ={}, flags={f"zenoh.{k}": v for k, v in flags.items()}).config.zenoh


def _get(conf, key):
    return json.loads(conf.get_json(key))


def test_defaults_are_zenohs_own():
    conf = build_zenoh_config(_section())
    assert _get(conf, "mode") in (None, "peer")


def test_file_then_overrides(tmp_path):
    path = tmp_path / "zenoh.json5"
    path.write_text('{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:7000"] }, '
                    '/* user settings survive */ scouting: { multicast: { enabled: false } } }')
    conf = build_zenoh_config(_section(config_file=str(path)))
    assert _get(conf, "mode") == "client"
    assert _get(conf, "connect/endpoints") == ["tcp/127.0.0.1:7000"]
    conf = build_zenoh_config(_section(config_file=str(path), mode="peer", connect=["tcp/127.0.0.1:7001"],
                                       listen=["tcp/127.0.0.1:7002"]))
    assert _get(conf, "mode") == "peer"
    assert _get(conf, "connect/endpoints") == ["tcp/127.0.0.1:7001"]
    assert _get(conf, "listen/endpoints") == ["tcp/127.0.0.1:7002"]
    assert _get(conf, "scouting/multicast/enabled") is False


def test_generic_overrides_and_their_errors(tmp_path):
    conf = build_zenoh_config(_section(overrides={"scouting/multicast/enabled": False}))
    assert _get(conf, "scouting/multicast/enabled") is False
    with pytest.raises(ValueError, match="zenoh.overrides.no/such/key"):
        build_zenoh_config(_section(overrides={"no/such/key": 1}))
    with pytest.raises(ValueError, match="zenoh.config_file"):
        build_zenoh_config(_section(config_file=str(tmp_path / "missing.json5")))


def test_tools_never_listen_or_route():
    section = client_section(_section(mode="router", listen=["tcp/127.0.0.1:7447"], connect=["tcp/127.0.0.1:1"]))
    assert section.mode == "peer" and section.listen == [] and section.connect == ["tcp/127.0.0.1:1"]
