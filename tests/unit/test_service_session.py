"""The zenoh config built from the ``zenoh`` section: the user's file, then the overrides."""

from __future__ import annotations

import errno
import json
import socket

import pytest
import zenoh

from slopemap.config import ZenohSection, load
from slopemap.service.session import build_zenoh_config, client_section, endpoints_config, zenoh_error_text

#: what a Rust source location in a zenoh error looks like: "... at /root/.cargo/.../src/lib.rs:1507."
RUST_LOCATION = ".rs:"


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


def _zerror(call) -> zenoh.ZError:
    with pytest.raises(zenoh.ZError) as info:
        call()
    return info.value


def test_a_real_zenoh_error_loses_its_rust_source_location(tmp_path):
    exc = _zerror(lambda: zenoh.Config.from_file(str(tmp_path / "missing.json5")))
    assert RUST_LOCATION in str(exc)  # what zenoh says, so the test sees a real location go
    assert zenoh_error_text(exc) == "No such file or directory (os error 2)"


def test_a_real_open_error_keeps_its_endpoint_and_os_error_but_no_location():
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        exc = _zerror(lambda: zenoh.open(endpoints_config(listen=[f"tcp/127.0.0.1:{port}"])))
    assert str(exc).count(RUST_LOCATION) == 2  # one per nested cause
    assert zenoh_error_text(exc) == (f"Can not create a new TCP listener bound to tcp/127.0.0.1:{port}: "
                                     f"[127.0.0.1:{port}: Address already in use (os error {errno.EADDRINUSE})]")


def test_a_real_config_value_error_is_reduced_to_serdes_message():
    conf = zenoh.Config()
    exc = _zerror(lambda: conf.insert_json5("scouting/multicast/enabled", json.dumps("yes")))
    assert zenoh_error_text(exc) == 'invalid type: string "yes", expected a boolean'


def test_a_real_json5_syntax_error_is_one_line_with_its_line_and_column(tmp_path):
    path = tmp_path / "broken.json5"
    path.write_text("{\n  mode: \n")
    text = zenoh_error_text(_zerror(lambda: zenoh.Config.from_file(str(path))))
    assert "\n" not in text and RUST_LOCATION not in text
    assert text.startswith("expected ") and text.endswith("(line 3, column 1)")


@pytest.mark.parametrize(
    ("raw", "clean"),
    [
        ("invalid port value at /root/.cargo/registry/src/index.crates.io-6f17d22bba15001f/zenoh-link-commons-1.0.0/"
         "src/lib.rs:62.", "invalid port value"),
        ("Missing TLS private key. at /home/ci/zenoh/io/utils.rs:532. at /home/ci/zenoh/io/unicast.rs:426:17.",
         "Missing TLS private key."),
        ("bad thing at C:\\Users\\ci\\.cargo\\git\\zenoh\\src\\lib.rs:9.", "bad thing"),
        ("bad thing at zenoh/src/api/config.rs:86", "bad thing"),
        ("Unable to connect to any of [Single(tcp/127.0.0.1:7447)]!", "Unable to connect to any of "
         "[Single(tcp/127.0.0.1:7447)]!"),  # an endpoint is not a source location
        ("listening at tcp/router.local:7447 failed", "listening at tcp/router.local:7447 failed"),
        ("bad value at /etc/zenoh/zenoh.json5:3", "bad value at /etc/zenoh/zenoh.json5:3"),  # the user's file, not Rust
    ],
)
def test_a_rust_source_location_is_stripped_and_nothing_else(raw, clean):
    assert zenoh_error_text(raw) == clean


def test_build_errors_carry_no_rust_source_location(tmp_path):
    with pytest.raises(ValueError) as info:
        build_zenoh_config(_section(overrides={"no/such/key": 1}))
    assert str(info.value) == "zenoh.overrides.no/such/key: zenoh rejected 1: unknown key"
    with pytest.raises(ValueError) as info:
        build_zenoh_config(_section(config_file=str(tmp_path / "missing.json5")))
    assert str(info.value) == f"zenoh.config_file {tmp_path / 'missing.json5'}: No such file or directory (os error 2)"
