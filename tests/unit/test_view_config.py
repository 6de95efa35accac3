"""The ``view`` section of the configuration: defaults, ranges, and errors that name the key."""

from __future__ import annotations

import pytest

from slopemap.config import ConfigError, load


def test_defaults_bind_loopback_on_8090():
    v = load(flags={}).config.view
    assert (v.host, v.port, v.foxglove, v.foxglove_port) == ("127.0.0.1", 8090, False, 8765)
    assert v.track_s == 60.0 and v.max_rate_hz == 10.0


@pytest.mark.parametrize("key, value", [("view.port", 0), ("view.port", 70000), ("view.foxglove_port", -1),
                                        ("view.track_s", 0), ("view.max_rate_hz", 0), ("view.max_rate_hz", 1000),
                                        ("view.host", "a b"), ("view.refresh_s", -1), ("view.max_clients", 0)])
def test_a_bad_value_is_an_error_naming_its_key(key, value):
    with pytest.raises(ConfigError) as err:
        load(flags={key: value})
    assert key in str(err.value)


def test_an_unknown_view_key_is_refused_with_its_name():
    with pytest.raises(ConfigError) as err:
        load(flags={"view.prot": 1})
    assert "view.prot" in str(err.value)


def test_flags_set_the_view():
    v = load(flags={"view.host": "0.0.0.0", "view.port": 9000, "view.foxglove": True}).config.view
    assert (v.host, v.port, v.foxglove) == ("0.0.0.0", 9000, True)
