"""Configuration: errors name the dotted key; file < environment < flags; TOML output round-trips."""

from __future__ import annotations

import subprocess
import sys
import tomllib

import pytest

from slopemap.config import ConfigError, load, parse_scalar, to_toml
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
    assert _error(file=str(path)) == "unknown key: core.lethal.letal_slope_deg"
    assert _error(flags={"publish.tile_layer": ["slope"]}) == "unknown key: publish.tile_layer"
    assert _error(environ={"SLOPEMAP_NOPE": "1"}) == "unknown key: nope"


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
    assert loaded.source_of("keys.ns") == "flag"
    assert loaded.source_of("core.grid.size_m") == "env"
    assert loaded.source_of("core.grid.resolution_m") == "file"
    assert loaded.source_of("core.grid.tile_size") == "default"
    assert cfg.keys.resolved()["cloud"] == "from_flag/ground_cloud"


def test_config_file_from_environment(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[reset]\npose_jump_m = 9.0\n")
    assert load(environ={"SLOPEMAP_CONFIG": str(path)}).config.reset.pose_jump_m == 9.0


def test_missing_or_broken_file(tmp_path):
    assert "not found" in _error(file=str(tmp_path / "none.toml"))
    bad = tmp_path / "bad.toml"
    bad.write_text("[core\n")
    assert "not valid TOML" in _error(file=str(bad))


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
