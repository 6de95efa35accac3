"""The ``[view]`` table: ``slopemap view``'s own model, read from the service's file; defaults, ranges,
errors that name the key; the service skips it and still refuses every other unknown key."""

from __future__ import annotations

import pytest

from slopemap.config import ConfigError, ServiceConfig, ViewConfig, key_patterns, load


def test_defaults_bind_loopback_on_8090():
    v = load(flags={}, environ={}, view=True).view
    assert (v.host, v.port, v.foxglove, v.foxglove_port) == ("127.0.0.1", 8090, False, 8765)
    assert v.track_s == 60.0 and v.max_rate_hz == 10.0


@pytest.mark.parametrize("key, value", [("view.port", 0), ("view.port", 70000), ("view.foxglove_port", -1),
                                        ("view.track_s", 0), ("view.max_rate_hz", 0), ("view.max_rate_hz", 1000),
                                        ("view.host", "a b"), ("view.refresh_s", -1), ("view.max_clients", 0)])
def test_a_bad_value_is_an_error_naming_its_key(key, value):
    with pytest.raises(ConfigError) as err:
        load(flags={key: value}, environ={}, view=True)
    assert key in str(err.value)


def test_an_unknown_view_key_is_refused_with_its_name():
    with pytest.raises(ConfigError) as err:
        load(flags={"view.prot": 1}, environ={}, view=True)
    assert str(err.value) == "unknown key: view.prot (did you mean view.port?)"


def test_flags_set_the_view():
    v = load(flags={"view.host": "0.0.0.0", "view.port": 9000, "view.foxglove": True}, environ={}, view=True).view
    assert (v.host, v.port, v.foxglove) == ("0.0.0.0", 9000, True)


def test_the_view_table_is_read_from_the_services_file(tmp_path):
    path = tmp_path / "slopemap.toml"
    path.write_text('[keys]\nns = "truck1"\n[view]\nport = 9000\ntrack_s = 30\n')
    loaded = load(file=str(path), environ={}, view=True)
    assert loaded.config.keys.ns == "truck1"
    assert (loaded.view.port, loaded.view.track_s) == (9000, 30.0)
    assert loaded.origin_of("view.port") == "file" and loaded.origin_of("view.host") == "default"


def test_the_service_model_has_no_view():
    assert "view" not in ServiceConfig.model_fields
    assert set(ViewConfig.model_fields) == {"view"}


def test_the_service_skips_the_view_table_whatever_it_holds(tmp_path):
    path = tmp_path / "shared.toml"
    path.write_text('[keys]\nns = "truck1"\n[view]\nport = 0\nprot = 1\n')
    loaded = load(file=str(path), environ={})
    assert loaded.config.keys.ns == "truck1"
    assert loaded.view_config is None
    with pytest.raises(RuntimeError, match="view=True"):
        loaded.view
    with pytest.raises(ConfigError, match="view.port"):  # the view itself refuses it
        load(file=str(path), environ={}, view=True)


def test_the_service_still_refuses_every_other_unknown_key(tmp_path):
    path = tmp_path / "shared.toml"
    path.write_text("[view]\nport = 9000\n[viewer]\nport = 9000\n")
    with pytest.raises(ConfigError) as err:
        load(file=str(path), environ={})
    assert str(err.value) == "unknown key: viewer (did you mean view?)"


def test_view_variables_in_a_shared_environment_are_known_keys():
    assert load(environ={"SLOPEMAP_VIEW__PORT": "9000"}).config == load(environ={}).config
    assert load(environ={"SLOPEMAP_VIEW__PORT": "9000"}, view=True).view.port == 9000
    with pytest.raises(ConfigError, match="SLOPEMAP_VIEW__PROT: unknown key view.prot"):
        load(environ={"SLOPEMAP_VIEW__PROT": "9000"})


def test_the_view_keys_are_keys_of_the_file():
    keys = {".".join(p.parts) for p in key_patterns()}
    assert {"view", "view.port", "view.max_clients"} <= keys
