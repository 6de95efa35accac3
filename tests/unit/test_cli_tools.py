"""The tools' command lines, run as a user runs them (``python -m slopemap.cli ...``): numeric flags
refused in one line, client tools offering only the flags they honour, and ``demo --bag``."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from slopemap_lab.process import child_env

REPO = Path(__file__).resolve().parents[2]
#: A client tool that got past its checks must not go looking for a service on the LAN.
NO_SCOUTING = ["--set", 'zenoh.overrides={"scouting/multicast/enabled"=false}']


def _cli(*args: str, timeout: float = 120.0, cwd: Path = REPO) -> subprocess.CompletedProcess:
    env = child_env()
    env["PYTHONPATH"] = str(REPO / "service") + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.run([sys.executable, "-m", "slopemap.cli", *args], capture_output=True, text=True,
                          timeout=timeout, env=env, cwd=str(cwd))


BAD_NUMBERS = [
    ("health", "--timeout", "-1", NO_SCOUTING),
    ("health", "--timeout", "nan", NO_SCOUTING),
    ("health", "--timeout", "0", NO_SCOUTING),
    ("snapshot", "--timeout", "-1", NO_SCOUTING),
    ("snapshot", "--timeout", "nan", NO_SCOUTING),
    ("snapshot", "--timeout", "inf", NO_SCOUTING),
    ("snapshot", "--scale", "0", NO_SCOUTING),
    ("snapshot", "--roses", "0", NO_SCOUTING),
    ("record", "--duration", "-1", NO_SCOUTING),
    ("record", "--duration", "nan", NO_SCOUTING),
    ("demo", "--seconds", "-1", []),
    ("demo", "--speed", "0", []),
    ("demo", "--rate", "nan", []),
    ("demo", "--pose-rate", "-5", []),
    ("demo", "--azimuth-step", "inf", []),
    ("demo", "--rings", "0", []),
    ("demo", "--radius", "-1", []),
    ("demo", "--seed", "-1", []),
    ("demo", "--scale", "0", []),
    ("demo", "--startup-timeout", "0", []),
]


@pytest.mark.parametrize(("cmd", "flag", "value", "extra"), BAD_NUMBERS,
                         ids=[f"{c} {f} {v}" for c, f, v, _ in BAD_NUMBERS])
def test_a_numeric_flag_out_of_range_is_refused_in_one_line_with_exit_2(tmp_path, cmd, flag, value, extra):
    positional = [str(tmp_path / "bag")] if cmd == "record" else []
    result = _cli(cmd, *positional, flag, value, *extra, cwd=tmp_path)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2, result.stderr
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    assert lines[0].startswith(f"slopemap {cmd}: {flag} must be ") and lines[0].endswith(f"got {value}")
    assert not (tmp_path / "bag").exists()


@pytest.mark.parametrize("cmd", ["health", "snapshot", "record", "replay"])
def test_client_tools_offer_neither_listen_nor_router_mode(cmd):
    result = _cli(cmd, "--help")
    assert result.returncode == 0, result.stderr
    assert "--listen" not in result.stdout
    assert "{peer,client}" in result.stdout and "router" not in result.stdout.split("--mode", 1)[1].split("\n")[0]


@pytest.mark.parametrize("cmd", ["health", "snapshot", "record"])
def test_client_tools_refuse_listen_as_an_unknown_argument(cmd):
    result = _cli(cmd, *(["out"] if cmd == "record" else []), "--listen", "tcp/127.0.0.1:7447")
    assert result.returncode == 2
    assert "unrecognized arguments: --listen" in result.stderr


@pytest.mark.parametrize("cmd", ["serve", "config"])
def test_serve_and_config_keep_listen_and_router_mode(cmd):
    result = _cli(cmd, "--help")
    assert result.returncode == 0, result.stderr
    assert "--listen" in result.stdout and "{peer,client,router}" in result.stdout


def test_demo_bag_writes_a_drive_that_replay_maps_without_options(tmp_path):
    bag = tmp_path / "drive"
    written = _cli("demo", "--bag", str(bag), "--seconds", "1", "--rings", "16", "--azimuth-step", "2",
                   cwd=tmp_path)
    assert written.returncode == 0, written.stderr
    assert f"wrote {bag} (scene berms: /odom 6, /points_ground 6, /tf_static 1)" in written.stdout
    assert f"try: slopemap replay {bag}" in written.stdout
    out = tmp_path / "replayed"
    replayed = _cli("replay", str(bag), "--out", str(out), "-q", cwd=tmp_path)
    assert replayed.returncode == 0, replayed.stderr
    clouds = json.loads((out / "metrics.json").read_text())["clouds"]
    assert clouds == {"received": 6, "processed": 6, "rejected": {}, "dropped": 0}


def test_demo_bag_refuses_an_existing_bag_before_casting(tmp_path):
    (tmp_path / "old").mkdir()
    result = _cli("demo", "--bag", str(tmp_path / "old"), cwd=tmp_path)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1
    assert lines[0] == f"slopemap demo: --bag: {tmp_path / 'old'} exists already; rosbag2 bags are never overwritten"


def test_snapshot_refuses_to_draw_several_layers_with_no_one_picture_before_querying():
    result = _cli("snapshot", "--layers", "roughness,height", "--out", "x.png", "--timeout", "30", *NO_SCOUTING)
    assert result.returncode == 2
    assert result.stderr.strip() == ("slopemap snapshot: --out draws slope or lethal, or cost, or any one layer; "
                                     "got roughness, height")


@pytest.mark.parametrize("cmd", ["serve", "config", "health"])
def test_an_unknown_flag_is_refused_with_the_subcommands_own_usage(cmd):
    result = _cli(cmd, "--bogus")
    assert result.returncode == 2
    assert f"usage: slopemap {cmd} " in result.stderr and f"slopemap {cmd}: error: unrecognized arguments: --bogus" \
        in result.stderr, result.stderr


@pytest.mark.parametrize(("argv", "said"), [
    (["snapshot", "--out", "run/"], "--out run/: is a folder"),
    (["snapshot", "--out", "noext"], "--out noext: must end in .png"),
    (["snapshot", "--out", "/no/such/folder/map.png"], "no folder /no/such/folder"),
    (["snapshot", "--scale", "1000"], "--scale must be <= 32"),
    (["schemas", "--out", "README.md"], "--out README.md: is a file"),
    (["bench", "core", "--json", "/no/such/folder/x.json"], "no folder /no/such/folder"),
])
def test_an_output_a_command_cannot_write_is_refused_in_one_line_before_any_work(argv, said):
    result = _cli(*argv, "--timeout", "0.1") if argv[0] == "snapshot" else _cli(*argv)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and said in lines[0] and "Traceback" not in result.stderr, result.stderr


def test_replay_refuses_a_busy_out_folder_before_it_opens_the_bag(tmp_path):
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("mine")
    result = _cli("replay", str(tmp_path / "no-such-bag"), "--out", str(tmp_path / "busy"))
    assert result.returncode == 2
    assert "holds files replay did not write (notes.txt)" in result.stderr and "no-such-bag" not in result.stderr


def test_demo_refuses_an_azimuth_step_finer_than_any_lidar():
    result = _cli("demo", "--azimuth-step", "1e-6")
    assert result.returncode == 2 and "--azimuth-step must be" in result.stderr and "MemoryError" not in result.stderr


def test_schemas_check_outside_the_repository_says_the_files_are_missing_not_drifted(tmp_path):
    result = _cli("schemas", "--check", cwd=tmp_path)
    assert result.returncode == 1
    assert "drifted" not in result.stderr and "no folder schemas" in result.stderr, result.stderr
    assert "slopemap schemas --out schemas" in result.stderr


def test_schemas_check_names_a_deleted_file_missing(tmp_path):
    assert _cli("schemas", "--out", "s", cwd=tmp_path).returncode == 0
    (tmp_path / "s" / "Tile.schema.json").unlink()
    result = _cli("schemas", "--check", "--out", "s", cwd=tmp_path)
    assert result.returncode == 1
    assert result.stderr.splitlines() == [f"schema missing: {Path('s') / 'Tile.schema.json'}",
                                          "write them with: slopemap schemas --out s"], result.stderr
