"""Configuration: errors name the dotted key; numbers are strict; file < environment < flags; TOML output
round-trips."""

from __future__ import annotations

import subprocess
import sys
import tomllib

import pytest

from slopemap.config import ConfigError, load, parse_scalar, to_toml
from slopemap.config import loading
from slopemap.cli.flags import add_config_flags, flags_from_args


def _error(**kwargs) -> str:
    with pytest.raises(ConfigError) as info:
        load(**{"environ": {}, **kwargs})
    return str(info.value)


def test_defaults_follow_the_contract():
    cfg = load(environ={}).config
    keys = cfg.keys.resolved()
    assert keys == {
        "cloud": "robot/ground_cloud",
        "pose": "robot/pose",
        "tile_prefix": "robot/slope_map/tile",
        "latest": "robot/slope_map/latest",
        "costmap": "robot/slope_map/costmap",
        "grid_map": "robot/slope_map/grid_map",
        "speed_mask": "robot/slope_map/speed_mask",
        "speed_filter_info": "robot/slope_map/speed_filter_info",
        "status": "robot/slope_map/status",
        "alive": "robot/slope_map/alive",
    }
    assert cfg.input.map_frame == "odom"
    assert cfg.publish.status_period_s == 1.0
    assert cfg.core.lethal.lethal_slope_deg == pytest.approx(16.7)
    assert cfg.zenoh.mode is None  # Zenoh's own default (peer)


def test_out_of_range_core_value_names_the_full_key():
    msg = _error(environ={"SLOPEMAP_CORE__LETHAL__LETHAL_SLOPE_DEG": "120"})
    assert msg.startswith("core.lethal.lethal_slope_deg: must be in (0, 90) deg, got 120")


def test_misspelt_key_is_unknown_with_its_full_path(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[core.lethal]\nletal_slope_deg = 20\n")
    assert _error(file=str(path)).startswith("unknown key: core.lethal.letal_slope_deg")
    assert _error(flags={"publish.tile_layer": ["slope"]}).startswith("unknown key: publish.tile_layer")
    assert _error(flags={"nope": 1}) == "unknown key: nope"


def test_a_misspelt_key_in_a_file_gets_the_closest_known_key(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[core.lethal]\nletal_slope_deg = 20\n")
    assert _error(file=str(path)) == ("unknown key: core.lethal.letal_slope_deg "
                                      "(did you mean core.lethal.lethal_slope_deg?)")


def test_a_misspelt_key_in_a_flag_gets_the_closest_known_key():
    assert _error(flags={"core.lethal.letal_slope_deg": 20}) == ("unknown key: core.lethal.letal_slope_deg "
                                                                 "(did you mean core.lethal.lethal_slope_deg?)")


def test_a_misspelt_environment_variable_gets_the_closest_key_and_its_variable():
    assert _error(environ={"SLOPEMAP_CORE__LETHAL__LETAL_SLOPE_DEG": "20"}) == (
        "environment variable SLOPEMAP_CORE__LETHAL__LETAL_SLOPE_DEG: unknown key core.lethal.letal_slope_deg "
        "(did you mean core.lethal.lethal_slope_deg, SLOPEMAP_CORE__LETHAL__LETHAL_SLOPE_DEG?)")


@pytest.mark.parametrize(
    ("key", "meant"),
    [
        ("core.lethl", "core.lethal"),  # a misspelt table
        ("core.lethl.lethal_slope_deg", "core.lethal.lethal_slope_deg"),
        ("lethal_slope_deg", "core.lethal.lethal_slope_deg"),  # the right name in the wrong table
        ("publish.tile_size", "core.grid.tile_size"),
        ("publish.expres", "publish.express"),
        ("input.extrinsics.lidar.translaton", "input.extrinsics.lidar.translation"),  # below a frame of the user's
    ],
)
def test_did_you_mean_finds_the_key_meant(key, meant):
    assert loading.suggest_key(key) == meant


@pytest.mark.parametrize("key", ["nope", "foo", "input.extrinsics.lidar.x", "keys.ns.x"])
def test_did_you_mean_suggests_nothing_for_a_key_like_no_other(key):
    assert loading.suggest_key(key) is None


@pytest.mark.parametrize("name", ["SLOPEMAP_CONFG", "SLOPEMAP_CONIFG", "slopemap_confi"])
def test_a_misspelt_config_file_variable_gets_the_variable_meant(name):
    meant = "SLOPEMAP_CONFIG" if name.isupper() else "slopemap_config"
    assert _error(environ={name: "x.toml"}).endswith(f"(did you mean {meant}, the configuration file?)")


def test_an_unknown_environment_variable_is_named():
    assert _error(environ={"SLOPEMAP_FOO": "1"}) == "environment variable SLOPEMAP_FOO: unknown key foo"


def test_lower_case_environment_variables_are_read():
    loaded = load(environ={"slopemap_keys__ns": "lower", "Slopemap_Core__Grid__Size_M": "30"})
    assert loaded.config.keys.ns == "lower"
    assert loaded.config.core.grid.size_m == 30.0
    assert loaded.origin_of("keys.ns") == "env"


def test_a_lower_case_variable_that_names_no_key_is_an_error_naming_it():
    assert _error(environ={"slopemap_foo": "1"}) == "environment variable slopemap_foo: unknown key foo"


def test_a_lower_case_variable_names_the_config_file(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[reset]\npose_jump_m = 9.0\n")
    assert load(environ={"slopemap_config": str(path)}).config.reset.pose_jump_m == 9.0


def test_two_variables_for_one_key_are_an_error_naming_both():
    msg = _error(environ={"SLOPEMAP_KEYS__NS": "a", "slopemap_keys__ns": "b"})
    assert msg == "environment variables SLOPEMAP_KEYS__NS and slopemap_keys__ns both set keys.ns: keep one"


def test_environment_variables_below_free_form_tables_are_accepted():
    loaded = load(environ={"SLOPEMAP_INPUT__EXTRINSICS__LIDAR__TRANSLATION": "[1.0, 0.0, 2.0]",
                           "SLOPEMAP_ZENOH__OVERRIDES__TIMESTAMPING": "{}"})
    assert loaded.config.input.extrinsics["lidar"].translation == (1.0, 0.0, 2.0)
    assert loaded.config.zenoh.overrides == {"timestamping": {}}


def test_a_missing_config_file_from_the_environment_names_the_variable(tmp_path):
    msg = _error(environ={"SLOPEMAP_CONFIG": str(tmp_path / "none.toml")})
    assert msg == f"config file not found: {tmp_path / 'none.toml'} (from environment variable SLOPEMAP_CONFIG)"


@pytest.mark.parametrize(
    ("endpoint", "reason"),
    [
        ("tcp/127.0.0.1:99999", "the port must be in 1..65535, got '99999'"),
        ("tcp/127.0.0.1:0", "the port must be in 1..65535, got '0'"),
        ("udp/127.0.0.1:x", "the port must be in 1..65535, got 'x'"),
        ("tls/router.example", "tls needs host:port"),
        ("quic/:7447", "quic needs host:port"),
        ("tcp/::1:7447", "an IPv6 address goes in brackets, tcp/[addr]:port"),
        ("ws/[::1]", "ws needs host:port"),
    ],
)
def test_an_endpoint_with_a_bad_port_names_its_key(endpoint, reason):
    msg = _error(flags={"zenoh.listen": [endpoint]})
    assert msg == f"zenoh.listen: endpoint {endpoint!r}: {reason}"


@pytest.mark.parametrize(
    "endpoint",
    ["tcp/127.0.0.1:7447", "tcp/router.local:7447", "udp/224.0.0.224:7447#iface=eth0", "tls/[::1]:7447",
     "quic/[fe80::1%eth0]:7447?prio=1", "ws/localhost:65535", "unixsock-stream//tmp/zenoh.sock",
     "serial//dev/ttyUSB0#baudrate=115200"],
)
def test_endpoints_zenoh_accepts_are_accepted(endpoint):
    assert load(environ={}, flags={"zenoh.connect": [endpoint]}).config.zenoh.connect == [endpoint]


@pytest.mark.parametrize(
    ("flags", "prefix"),
    [
        ({"keys.ns": "a/*"}, "keys.ns: "),
        ({"keys.costmap": "{robot}/costmap"}, "keys.costmap: "),
        ({"publish.tile_layers": ["slope", "slop"]}, "publish.tile_layers: unknown layer 'slop'"),
        ({"input.pose_tolerance_ms": -1}, "input.pose_tolerance_ms: "),
        ({"input.extrinsics.lidar.rotation": [0, 0, 0, 2]}, "input.extrinsics.lidar.rotation: must be a unit quaternion"),
        ({"zenoh.mode": "clint"}, "zenoh.mode: "),
        ({"zenoh.connect": ["127.0.0.1:7447"]}, "zenoh.connect: "),
        ({"core.grid.tile_size": "big"}, "core.grid.tile_size: "),
        ({"input.map_frame": "base_link"}, "input: map_frame and vehicle_frame must differ"),
        ({"core.traverse.speed_table": [[0, 5.0], [10, 2.5], [10, 1.0]]}, "core.traverse.speed_table: "),
        ({"core.traverse.speed_table": [[0, 5.0], [-1, 2.5]]}, "core.traverse.speed_table: "),
        ({"core.traverse.heading_bins": 17}, "core.traverse.heading_bins: "),
        ({"core.traverse.heading_bins": 0}, "core.traverse.heading_bins: "),
        ({"core.traverse.max_roll_deg": -5}, "core.traverse.max_roll_deg: "),
        ({"core.traverse.max_pitch_up_deg": 90}, "core.traverse.max_pitch_up_deg: "),
        ({"core.traverse.roughness_speed_gain": -0.1}, "core.traverse.roughness_speed_gain: "),
        ({"publish.speed_mask_topic": "slope_map/speed_mask"}, "publish.speed_mask_topic: must be a ROS 2 topic"),
        ({"core.traverse.enabled": False, "publish.tile_layers": ["slope", "speed_limit"]},
         "publish.tile_layers: speed_limit needs core.traverse.enabled = true"),
    ],
)
def test_bad_values_name_their_key(flags, prefix):
    assert _error(flags=flags).startswith(prefix)


@pytest.mark.parametrize(
    ("toml", "message"),
    [
        ('[core.grid]\nresolution_m = "0.3"\n', "core.grid.resolution_m: must be a number, got '0.3'"),
        ('[core.grid]\ntile_size = "128"\n', "core.grid.tile_size: must be an integer, got '128'"),
        ("[core.grid]\ntile_size = true\n", "core.grid.tile_size: must be an integer, got True"),
        ('[core.traverse]\nmax_speed_mps = "3"\n', "core.traverse.max_speed_mps: must be a number, got '3'"),
        ('[core.traverse]\nspeed_table = [[0, "5"]]\n',
         "core.traverse.speed_table: must hold numbers, got '5' in [[0, '5']]"),
        ('[input.ground_segmentation]\nmax_range_m = "80"\n',
         "input.ground_segmentation.max_range_m: must be a number, got '80'"),
        ('[input.ground_segmentation]\nrings_per_zone = [4, "4", 4, 4]\n',
         "input.ground_segmentation.rings_per_zone: must hold numbers, got '4' in [4, '4', 4, 4]"),
        ('[input]\npose_max_gap_ms = "600"\n', "input.pose_max_gap_ms: must be a number, got '600'"),
        ('[input.extrinsics.lidar]\ntranslation = ["1", 0, 0]\n',
         "input.extrinsics.lidar.translation: must hold numbers, got '1' in ['1', 0, 0]"),
        ('[publish]\nmin_period_s = "0.5"\n', "publish.min_period_s: must be a number, got '0.5'"),
        ('[compute]\nthreads = "2"\n', "compute.threads: must be an integer, got '2'"),
        ('[compute]\nsegmentation_workers = "2"\n', "compute.segmentation_workers: must be an integer, got '2'"),
    ],
)
def test_a_number_given_as_a_string_is_refused_naming_its_key(tmp_path, toml, message):
    path = tmp_path / "strings.toml"
    path.write_text(toml)
    assert _error(file=str(path)) == message


def test_a_number_given_as_a_string_in_the_view_table_is_refused_naming_its_key():
    assert _error(flags={"view.port": "9000"}, view=True) == "view.port: must be an integer, got '9000'"


def test_an_integer_is_a_float(tmp_path):
    path = tmp_path / "ints.toml"
    path.write_text("[core.grid]\nresolution_m = 1\nsize_m = 40\n[core.traverse]\nspeed_table = [[0, 5], [10, 2]]\n"
                    "[input.extrinsics.lidar]\ntranslation = [1, 0, 2]\n[publish]\nmin_period_s = 1\n")
    cfg = load(file=str(path), environ={}).config
    assert cfg.core.grid.resolution_m == 1.0 and isinstance(cfg.core.grid.resolution_m, float)
    assert cfg.core.traverse.speed_table == ((0.0, 5.0), (10.0, 2.0))
    assert cfg.input.extrinsics["lidar"].translation == (1.0, 0.0, 2.0)
    assert cfg.publish.min_period_s == 1.0


def test_an_environment_variable_that_is_no_number_is_refused_naming_its_key():
    assert _error(environ={"SLOPEMAP_CORE__GRID__SIZE_M": "fifty"}) == "core.grid.size_m: must be a number, got 'fifty'"


def test_a_core_range_error_is_named_from_the_params_error_field_not_its_wording(monkeypatch):
    # The key comes from ParamError.field; a sentence in any wording keeps its key.
    from slopemap.core import fields

    def check(name, ok, value, requirement):
        if not ok:
            raise fields.ParamError(name, f"is out of bounds ({requirement}): {value!r}")

    monkeypatch.setattr("slopemap.core.params.check", check)
    assert _error(flags={"core.lethal.lethal_slope_deg": 120}) == (
        "core.lethal.lethal_slope_deg: is out of bounds (in (0, 90) deg): 120.0")


def test_the_origin_of_a_value_is_default_file_env_or_flag():
    from typing import get_args

    from slopemap.config import Origin

    assert set(get_args(Origin)) == {"default", "file", "env", "flag"}


def test_precedence_file_then_env_then_flag(tmp_path):
    path = tmp_path / "slopemap.toml"
    path.write_text('[keys]\nns = "from_file"\n[core.grid]\nresolution_m = 0.5\nsize_m = 40.0\n'
                    '[publish]\ntile_layers = ["cost"]\n')
    env = {"SLOPEMAP_KEYS__NS": "from_env", "SLOPEMAP_CORE__GRID__SIZE_M": "30",
           "SLOPEMAP_PUBLISH__TILE_LAYERS": "slope,lethal"}
    loaded = load(file=str(path), environ=env, flags={"keys.ns": "from_flag"})
    cfg = loaded.config
    assert cfg.keys.ns == "from_flag"
    assert cfg.core.grid.size_m == 30.0
    assert cfg.core.grid.resolution_m == 0.5
    assert cfg.publish.tile_layers == ["slope", "lethal"]
    assert loaded.origin_of("keys.ns") == "flag"
    assert loaded.origin_of("core.grid.size_m") == "env"
    assert loaded.origin_of("core.grid.resolution_m") == "file"
    assert loaded.origin_of("core.grid.tile_size") == "default"
    assert cfg.keys.resolved()["cloud"] == "from_flag/ground_cloud"


def test_the_origin_of_a_free_table_is_the_latest_of_the_keys_set_below_it(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('[zenoh.overrides]\n"scouting/multicast/enabled" = false\n')
    loaded = load(file=str(path), environ={"SLOPEMAP_ZENOH__OVERRIDES__TIMESTAMPING": "{}"})
    assert loaded.origin_of("zenoh.overrides") == "env"
    assert loaded.origin_of("zenoh.overrides.scouting/multicast/enabled") == "file"
    assert load(file=str(path), environ={}).origin_of("zenoh.overrides") == "file"
    assert load(environ={}).origin_of("zenoh.overrides") == "default"


def test_config_file_from_environment(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[reset]\npose_jump_m = 9.0\n")
    assert load(environ={"SLOPEMAP_CONFIG": str(path)}).config.reset.pose_jump_m == 9.0


def test_missing_or_broken_file(tmp_path):
    assert "not found" in _error(file=str(tmp_path / "none.toml"))
    bad = tmp_path / "bad.toml"
    bad.write_text("[core\n")
    assert "not valid TOML" in _error(file=str(bad))


def test_a_file_that_is_not_utf8_is_a_config_error_naming_the_file_and_line(tmp_path):
    path = tmp_path / "latin1.toml"
    path.write_bytes('[keys]\nns = "café"\n'.encode("latin-1"))
    assert _error(file=str(path)) == (f"config file {path}: not UTF-8 text (byte 0xe9 on line 2); "
                                      "TOML files are UTF-8")


def test_a_directory_as_config_file_names_the_file(tmp_path):
    assert _error(file=str(tmp_path)) == f"config file {tmp_path}: Is a directory"


def test_an_unreadable_config_file_names_the_file(tmp_path, monkeypatch):
    path = tmp_path / "secret.toml"
    path.write_text("")

    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied", str(path))

    # root reads any file, so the refusal is the operating system's as a user meets it
    monkeypatch.setattr(loading, "open", refuse, raising=False)
    assert _error(file=str(path)) == f"config file {path}: Permission denied"


@pytest.mark.parametrize("command", ["config", "serve"])
def test_a_non_utf8_config_file_exits_2_with_one_line_and_no_traceback(tmp_path, command):
    path = tmp_path / "latin1.toml"
    path.write_bytes('[keys]\nns = "café"\n'.encode("latin-1"))
    proc = subprocess.run([sys.executable, "-m", "slopemap", command, "--config", str(path)], capture_output=True,
                          text=True, timeout=60, env={"PATH": "/usr/bin:/bin"})
    assert proc.returncode == 2
    assert proc.stderr.splitlines() == [f"slopemap {command}: config file {path}: not UTF-8 text (byte 0xe9 on "
                                        "line 2); TOML files are UTF-8"]


def test_model_is_frozen():
    cfg = load(environ={}).config
    with pytest.raises(Exception):
        cfg.keys.ns = "x"  # type: ignore[misc]


def test_scalar_parsing():
    assert parse_scalar("20") == 20
    assert parse_scalar("0.5") == 0.5
    assert parse_scalar("true") is True
    assert parse_scalar("truck1") == "truck1"
    assert parse_scalar('["a", "b"]') == ["a", "b"]
    assert parse_scalar("inf") == float("inf")


def test_toml_output_round_trips_and_names_sources(tmp_path):
    loaded = load(environ={"SLOPEMAP_KEYS__NS": "t1"},
                    flags={"input.extrinsics.velodyne.translation": [1.0, 0.0, 2.0],
                           "zenoh.overrides": {"scouting/multicast/enabled": False}})
    text = to_toml(loaded)
    assert 'ns = "t1"  # env' in text
    assert "translation = [1.0, 0.0, 2.0]  # flag" in text
    assert 'overrides = {"scouting/multicast/enabled" = false}  # flag' in text  # set below it, key by key
    assert "max_range_m = inf  # default" in text
    path = tmp_path / "out.toml"
    path.write_text(text)
    again = load(file=str(path), environ={}).config
    assert again == loaded.config
    assert tomllib.loads(text)["zenoh"]["overrides"] == {"scouting/multicast/enabled": False}


def test_cli_flags_map_to_keys():
    import argparse

    parser = argparse.ArgumentParser()
    add_config_flags(parser)
    args = parser.parse_args(["--mode", "client", "--connect", "tcp/127.0.0.1:1", "--connect", "tcp/127.0.0.1:2",
                              "--ns", "r2", "--set", "core.lethal.lethal_slope_deg=20"])
    flags = flags_from_args(args)
    assert flags == {"zenoh.mode": "client", "zenoh.connect": ["tcp/127.0.0.1:1", "tcp/127.0.0.1:2"],
                     "keys.ns": "r2", "core.lethal.lethal_slope_deg": 20}


def test_config_command_exit_codes(tmp_path):
    env = {"PATH": "/usr/bin:/bin"}
    ok = subprocess.run([sys.executable, "-m", "slopemap.cli", "config", "--ns", "x"], capture_output=True,
                        text=True, timeout=60, env=env)
    assert ok.returncode == 0, ok.stderr
    assert 'ns = "x"  # flag' in ok.stdout
    bad = subprocess.run([sys.executable, "-m", "slopemap.cli", "config", "--set", "core.lethal.lethal_slope_deg=120"],
                         capture_output=True, text=True, timeout=60, env=env)
    assert bad.returncode == 2
    assert "core.lethal.lethal_slope_deg: must be in (0, 90) deg" in bad.stderr


def test_a_cloud_source_with_unset_keys_writes_as_toml_and_reads_back(tmp_path):
    loaded = load(environ={}, flags={"input.clouds": [{"key": "{ns}/lidar", "kind": "raw",
                                                       "extrinsic": {"translation": [0.0, 0.0, 0.7]}}]})
    text = to_toml(loaded)
    assert "None" not in text and "topic" not in text.split("clouds = ")[1].split("\n")[0]
    path = tmp_path / "out.toml"
    path.write_text(text)
    assert load(file=str(path), environ={}).config == loaded.config


def test_segmentation_workers_below_zero_are_refused_naming_the_key():
    assert _error(flags={"compute.segmentation_workers": -1}).startswith("compute.segmentation_workers: ")
