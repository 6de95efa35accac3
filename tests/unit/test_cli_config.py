"""`slopemap config` describes every key and checks the zenoh config; `slopemap serve` exits 2 for a
configuration zenoh refuses and 1 for a network that fails it."""

from __future__ import annotations

import dataclasses
import errno
import re
import socket
import subprocess
import sys
import tomllib

import pydantic
import pytest
import zenoh

from slopemap.cli.errors import EXIT_FAILURE, EXIT_USAGE, ToolExit
from slopemap.cli.session import open_client_session, open_failure_code
from slopemap.config import ServiceConfig, describe, key_patterns, load
from slopemap.config.writer import unset_meaning
from slopemap.core import fields
from slopemap.service.session import endpoints_config

ENV = {"PATH": "/usr/bin:/bin"}
NO_SCOUTING = '{"scouting/multicast/enabled"=false}'
#: flags that put every kind of key in the output: a frame's extrinsic table and an inline override
FLAGS = {"input.extrinsics.velodyne.translation": [1.0, 0.0, 2.0],
         "zenoh.overrides": {"scouting/multicast/enabled": False}}
CLI_FLAGS = ["--set", "input.extrinsics.velodyne.translation=[1.0, 0.0, 2.0]",
             "--set", f"zenoh.overrides={NO_SCOUTING}"]

_TABLE = re.compile(r"^\[(.+)\]$")
_KEY = re.compile(r'^([A-Za-z0-9_-]+|"[^"]*") = ')
_UNSET = re.compile(r'^# ([A-Za-z0-9_-]+) =   \(unset(.*?)\)  # ')


def _slopemap(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "slopemap", *args], capture_output=True, text=True, timeout=timeout,
                          env=ENV)


@pytest.fixture(scope="module")
def annotated() -> str:
    proc = _slopemap("config", *CLI_FLAGS)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def _described_keys(text: str) -> dict[str, str | None]:
    """dotted key -> the description comment on the line above it (None if there is none), walking the output."""
    keys: dict[str, str | None] = {}
    table = ""
    previous = ""
    for line in text.splitlines():
        header = _TABLE.match(line)
        key = _KEY.match(line) or _UNSET.match(line)
        if header:
            table = header.group(1)
        elif key:
            name = key.group(1).strip('"')
            above = previous[2:] if previous.startswith("# ") and not _UNSET.match(previous) else None
            keys[f"{table}.{name}" if table else name] = above
        previous = line
    return keys


def test_every_key_of_the_model_has_a_description():
    missing = [".".join(p.parts) for p in key_patterns() if not describe(".".join(p.parts).replace("*", "lidar"))]
    assert missing == []


def test_every_key_in_the_output_has_its_description_above_it(annotated):
    keys = _described_keys(annotated)
    expected = {".".join(p.parts).replace("*", "velodyne") for p in key_patterns() if p.kind in ("leaf", "free")}
    assert set(keys) == expected
    assert {key: text for key, text in keys.items() if text != describe(key)} == {}


@pytest.mark.parametrize(
    ("key", "text"),
    [
        ("core.instant.min_points_per_cell", "a cell with fewer points stays empty."),
        ("core.fusion.direction_min_slope_deg", "measurements flatter than this leave the direction untouched"),
        ("core.lethal.vegetation_filter", "switch for the vegetation heuristic."),
        ("publish.express", "send map samples without batching"),
        ("publish.grid_map_layers", "layers of the GridMap"),
        ("input.roughness_field", "per-point roughness"),
    ],
)
def test_the_output_describes_a_key(annotated, key, text):
    assert text in (_described_keys(annotated)[key] or "")


def test_a_description_is_its_fields_metadata_not_its_docstring(monkeypatch):
    from slopemap.core.params import InstantParams

    text = ("a cell's gradient is valid only if all nine smoothed inputs had all nine of their own inputs valid "
            "(extension; the paper is silent).")
    assert describe("core.instant.gradient_full_support") == text
    monkeypatch.setattr(InstantParams, "__doc__", "Something.\n\nAttributes:\n    gradient_full_support: other.\n")
    assert describe("core.instant.gradient_full_support") == text
    assert describe("publish.express") == ServiceConfig.model_fields["publish"].annotation.model_fields[
        "express"].description


def _parameter_dataclasses() -> list[type]:
    from slopemap.core import params
    from slopemap.segment.params import SegmentationParams

    found = [obj for obj in vars(params).values() if isinstance(obj, type) and dataclasses.is_dataclass(obj)]
    return [*found, SegmentationParams]


def test_every_parameter_field_carries_its_description_and_an_optional_one_its_unset_meaning():
    for cls in _parameter_dataclasses():
        for field in dataclasses.fields(cls):
            assert field.metadata.get(fields.DESCRIPTION), f"{cls.__name__}.{field.name} has no description"
            assert (fields.UNSET in field.metadata) == (field.default is None), f"{cls.__name__}.{field.name}"


def test_every_optional_key_says_in_metadata_what_unset_means():
    for pattern in key_patterns():
        if pattern.kind != "leaf":
            continue
        key = ".".join(pattern.parts).replace("*", "lidar")
        owner = pattern.owner
        default = (owner.model_fields[pattern.name].default if issubclass(owner, pydantic.BaseModel)
                   else next(f.default for f in dataclasses.fields(owner) if f.name == pattern.name))
        assert (unset_meaning(key) is not None) == (default is None), key


def test_descriptions_are_single_lines_with_what_unset_means_said_once():
    for pattern in key_patterns():
        key = ".".join(pattern.parts).replace("*", "lidar")
        text = describe(key)
        assert text and text == " ".join(text.split()) and text.isprintable() and "``" not in text, key
        meaning = unset_meaning(key)
        if meaning is not None:
            assert text.endswith(f" (unset: {meaning})") and text.count("unset") == 1, key
        else:
            assert "(unset: " not in text and "None: " not in text, key


def test_the_writer_parses_no_docstring():
    import inspect

    from slopemap.config import writer

    source = inspect.getsource(writer)
    assert "__doc__" not in source and "Attributes:" not in source and "inspect" not in source


def test_an_unset_value_says_what_unset_means(annotated):
    unset = dict(_UNSET.match(line).groups() for line in annotated.splitlines() if _UNSET.match(line))
    assert unset["mode"] == ": Zenoh's default, peer"
    assert unset["max_speed_mps"] == ": the table's first speed"
    assert all(meaning.startswith(": ") and len(meaning) > 2 for meaning in unset.values()), unset


def test_a_table_header_has_its_description_above_it(annotated):
    lines = annotated.splitlines()
    assert lines[lines.index("[core.grid]") - 1] == "# The rolling window."
    assert lines[lines.index("[input.extrinsics.velodyne]") - 1].startswith("# A sensor's static pose")


def test_the_annotated_output_parses_and_loads_back_to_the_same_config(annotated, tmp_path):
    tomllib.loads(annotated)
    path = tmp_path / "annotated.toml"
    path.write_text(annotated)
    assert load(file=str(path), environ={}).config == load(environ={}, flags=FLAGS).config


def test_the_plain_output_has_no_descriptions_and_loads_back(tmp_path):
    proc = _slopemap("config", "--plain", *CLI_FLAGS)
    assert proc.returncode == 0, proc.stderr
    comments = [line for line in proc.stdout.splitlines() if line.startswith("#")]
    assert comments and all(re.match(r"^# [a-z_]+ =   \(unset: ", line) for line in comments)
    path = tmp_path / "plain.toml"
    path.write_text(proc.stdout)
    assert load(file=str(path), environ={}).config == load(environ={}, flags=FLAGS).config


def test_config_checks_and_prints_the_view_table_of_the_file(tmp_path):
    path = tmp_path / "shared.toml"
    path.write_text("[view]\nport = 9000\n")
    proc = _slopemap("config", "--config", str(path))
    assert proc.returncode == 0, proc.stderr
    assert "port = 9000  # file" in proc.stdout.split("[view]")[1]
    path.write_text("[view]\nport = 0\n")
    proc = _slopemap("config", "--config", str(path))
    assert proc.returncode == 2
    assert proc.stderr.splitlines() == ["slopemap config: view.port: Input should be greater than or equal to 1, got 0"]


def test_serve_skips_the_view_table_of_a_shared_file_and_refuses_any_other_unknown_table(tmp_path):
    # A port out of range makes serve exit 2 before it opens a session: reaching that check shows the
    # [view] table, bad as it is for the view, did not stop the service.
    path = tmp_path / "shared.toml"
    path.write_text('[zenoh]\nlisten = ["tcp/127.0.0.1:99999"]\n[view]\nport = 0\nprot = 1\n')
    proc = _slopemap("serve", "--config", str(path), timeout=20)
    assert proc.returncode == 2
    assert proc.stderr.splitlines() == ["slopemap serve: zenoh.listen: endpoint 'tcp/127.0.0.1:99999': "
                                        "the port must be in 1..65535, got '99999'"]
    path.write_text("[view]\nport = 9000\n[viewer]\nport = 9000\n")
    proc = _slopemap("serve", "--config", str(path), timeout=20)
    assert proc.returncode == 2
    assert proc.stderr.splitlines() == ["slopemap serve: unknown key: viewer (did you mean view?)"]


def test_config_with_a_missing_zenoh_file_exits_2_naming_it(tmp_path):
    missing = tmp_path / "missing.json5"
    proc = _slopemap("config", "--zenoh-config", str(missing))
    assert proc.returncode == 2
    assert proc.stderr.splitlines() == [f"slopemap config: zenoh.config_file {missing}: No such file or directory "
                                        "(os error 2)"]
    assert proc.stdout == ""


def test_config_with_a_zenoh_file_zenoh_refuses_exits_2_with_its_line(tmp_path):
    path = tmp_path / "zenoh.json5"
    path.write_text('{ mode: "clint" }')
    proc = _slopemap("config", "--zenoh-config", str(path))
    assert proc.returncode == 2
    assert proc.stderr.splitlines() == [f"slopemap config: zenoh.config_file {path}: JSON error: unknown variant "
                                        "`clint`, expected one of `router`, `peer`, `client` (line 1, column 9)"]


def test_serve_with_a_port_out_of_range_exits_2_at_once_naming_zenoh_listen():
    proc = _slopemap("serve", "--listen", "tcp/127.0.0.1:99999", "--set", f"zenoh.overrides={NO_SCOUTING}",
                     timeout=20)
    assert proc.returncode == 2
    assert proc.stderr.splitlines() == ["slopemap serve: zenoh.listen: endpoint 'tcp/127.0.0.1:99999': "
                                        "the port must be in 1..65535, got '99999'"]


def test_serve_exits_2_when_zenoh_refuses_its_config_file_at_open(tmp_path):
    # zenoh reads a port out of range from its own file without a word, and refuses it at open
    path = tmp_path / "zenoh.json5"
    path.write_text('{ listen: { endpoints: ["tcp/127.0.0.1:99999"] }, scouting: { multicast: { enabled: false } } }')
    proc = _slopemap("serve", "--zenoh-config", str(path), timeout=30)
    assert proc.returncode == 2
    assert proc.stderr.splitlines() == ["slopemap serve: zenoh refused the configuration: invalid port value"]


def test_serve_exits_1_when_its_port_is_in_use():
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        proc = _slopemap("serve", "--listen", f"tcp/127.0.0.1:{port}", "--set", f"zenoh.overrides={NO_SCOUTING}",
                         timeout=30)
    assert proc.returncode == 1
    [line] = proc.stderr.splitlines()
    assert line.endswith(f"ERROR slopemap: cannot open the Zenoh session: Can not create a new TCP listener bound to "
                         f"tcp/127.0.0.1:{port}: [127.0.0.1:{port}: Address already in use "
                         f"(os error {errno.EADDRINUSE})]")


def _open_error(conf: zenoh.Config) -> zenoh.ZError:
    with pytest.raises(zenoh.ZError) as info:
        zenoh.open(conf).close()
    return info.value


def test_a_port_in_use_is_a_run_time_failure():
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        exc = _open_error(endpoints_config(listen=[f"tcp/127.0.0.1:{busy.getsockname()[1]}"]))
    assert open_failure_code(exc) == EXIT_FAILURE


def test_an_unreachable_router_is_a_run_time_failure():
    with socket.socket() as probe:  # a port nothing listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    assert open_failure_code(_open_error(endpoints_config(mode="client", connect=[f"tcp/127.0.0.1:{port}"]))) \
        == EXIT_FAILURE


@pytest.mark.parametrize(
    "conf",
    [
        lambda: endpoints_config(listen=["tcp/127.0.0.1:99999"]),  # "invalid port value"
        lambda: endpoints_config(listen=["foo/127.0.0.1:7447"]),  # "Unicast not supported for foo protocol"
        lambda: endpoints_config(mode="client"),  # "No peer specified and multicast scouting deactivated!"
    ],
)
def test_zenoh_refusing_a_value_at_open_is_a_configuration_error(conf):
    assert open_failure_code(_open_error(conf())) == EXIT_USAGE


def test_a_tool_that_cannot_open_its_session_says_why_on_one_line_without_source_paths(capsys):
    with pytest.raises(ToolExit) as stop:
        open_client_session("slopemap health", endpoints_config(listen=["tcp/127.0.0.1:99999"]))
    assert stop.value.code == 2  # zenoh refused a value of the configuration
    assert capsys.readouterr().err == "slopemap health: cannot open the Zenoh session: invalid port value\n"
