"""`slopemap bench` says on what it ran: the header above its table and the ``environment`` of its
JSON (CPU, cores, library versions, thread settings). A one-figure stand-in suite keeps the run
instant; no timing is asserted."""

from __future__ import annotations

import argparse
import json
import sys
import types

import pytest

from slopemap_lab.bench.common import Result, environment
from slopemap_lab.cli import bench

KEYS = ("cpu_model", "cpu_count", "cpu_affinity", "python", "numpy", "opencv", "opencv_threads_default",
        "opencv_threads_bench", "numba", "numba_threading_layer", "numba_num_threads")


@pytest.fixture
def stand_in_suite(monkeypatch):
    module = types.ModuleType("stand_in_suite")
    module.run = lambda *, quick: [Result("stand_in.figure", 1.0, 2.0)]
    monkeypatch.setitem(sys.modules, "stand_in_suite", module)
    monkeypatch.setattr(bench, "SUITES", {"stand_in": "stand_in_suite"})


def _run(*argv: str) -> int:
    parser = argparse.ArgumentParser()
    bench.configure(parser)
    return bench.run(parser.parse_args(list(argv)))


def test_the_environment_names_the_cpu_the_cores_the_libraries_and_their_threads():
    env = environment()
    assert set(KEYS) <= env.keys()
    assert env["cpu_model"] and env["cpu_count"] >= 1 and 1 <= len(env["cpu_affinity"]) <= env["cpu_count"]
    assert env["numba_num_threads"] >= 1 and env["opencv_threads_bench"] >= 1


def test_every_run_prints_the_header_and_writes_it_into_its_json(stand_in_suite, tmp_path, capsys):
    out = tmp_path / "run.json"
    assert _run("stand_in", "--json", str(out)) == 0
    printed = capsys.readouterr().out
    header = printed[:printed.index("benchmark")]
    for key in KEYS:
        assert f"[env] {key}: " in header, key
    assert "stand_in.figure" in printed
    written = json.loads(out.read_text())
    assert set(KEYS) <= written["environment"].keys()
    assert [r["name"] for r in written["results"]] == ["stand_in.figure"]


def test_json_on_stdout_stays_json_and_the_header_goes_to_stderr(stand_in_suite, capsys):
    assert _run("stand_in", "--json", "-") == 0
    captured = capsys.readouterr()
    assert set(KEYS) <= json.loads(captured.out)["environment"].keys()
    assert "[env] cpu_model: " in captured.err
