"""`slopemap demo` as a user runs it: a real subprocess that starts the service as its own process,
drives a short scene through it on loopback, and writes the PNG, the JSON report and the config."""

from __future__ import annotations

import json
import subprocess
import sys

import cv2
import svc


def run_demo(tmp_path, *args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "slopemap.cli", "demo", "--out", str(tmp_path / "out"), *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=svc.service_env(),
                          cwd=str(tmp_path))


def test_a_short_ridge_drive_writes_a_map_picture_and_sane_metrics(tmp_path):
    proc = run_demo(tmp_path, "--scenes", "ridge", "--seconds", "3")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    out = tmp_path / "out"
    image = cv2.imread(str(out / "ridge.png"))
    assert image is not None and image.shape[0] > 300 and image.shape[1] > 3 * 300
    report = json.loads((out / "report.json").read_text())
    assert report["error"] is None
    m = report["scenes"]["ridge"]
    assert m["frames"] == 16 and m["clouds_processed"] == 16 and m["clouds_rejected"] == {}
    assert m["clouds_dropped_overload"] == 0 and m["poses"] >= 10 * (m["frames"] - 1)
    assert 0 < m["slope_rmse_deg"] < 2.0
    assert m["lethal_iou"] > 0.9 and m["lethal_precision"] > 0.9
    assert 0 < m["update_ms_p50"] <= m["update_ms_p95"]
    # the filter-off twin saw exactly the service's clouds: same slope layer, cell for cell
    assert m["twin_slope_max_diff_deg"] == 0.0 and m["twin_slope_unknown_mismatch_cells"] == 0
    assert m["service"]["exit_code"] == 0 and m["service"]["endpoint"].startswith("tcp/127.0.0.1:")
    assert [c["status"] for c in report["acceptance"]] == ["SKIP", "SKIP", "SKIP"]
    assert "ridge" in proc.stdout and "SKIP berms" in proc.stdout
    assert "[1/1] ridge" in proc.stderr  # progress, plain lines when not a TTY
    assert "[core.lethal]" in (out / "config.toml").read_text()


def test_cdr_input_maps_the_same_way(tmp_path):
    proc = run_demo(tmp_path, "--scenes", "vegetation", "--seconds", "1", "--format", "cdr")
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    m = report["scenes"]["vegetation"]
    assert m["clouds_processed"] == m["frames"] == 6, proc.stderr
    assert m["twin_slope_max_diff_deg"] == 0.0
    assert proc.returncode in (0, 1)  # one second may not show enough vegetation for the check


def test_a_service_that_refuses_its_config_stops_the_demo_with_the_reason(tmp_path):
    proc = run_demo(tmp_path, "--scenes", "ridge", "--seconds", "1", "--set", "core.lethal.no_such_key=1",
                    timeout=40.0)
    assert proc.returncode == 3, proc.stdout + proc.stderr
    assert "failed to start" in proc.stderr and "core.lethal.no_such_key" in proc.stderr
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert "core.lethal.no_such_key" in report["error"]


def test_bad_arguments_exit_2_before_any_service(tmp_path):
    proc = run_demo(tmp_path, "--scenes", "moon")
    assert proc.returncode == 2 and "unknown scene 'moon'" in proc.stderr


def test_the_forest_under_a_tilted_mount_maps_the_ground_it_sees_as_a_level_one(tmp_path):
    # Two seconds of each: the level robot, then the same drive with the sensor pitched 19 deg,
    # sweeping while it drives, its scans sent organized with zero no-returns and point times.
    proc = run_demo(tmp_path, "--scenes", "forest,forest_tilted", "--seconds", "2", timeout=120.0)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    raws = report["raw_clouds"]
    for name in ("forest", "forest_tilted"):
        assert raws[name]["clouds_processed"] == raws[name]["frames"] > 0
        assert raws[name]["ground_seen_known_fraction"] >= 0.8, raws[name]
        assert raws[name]["terrain_slope_median_err_deg"] <= 1.5, raws[name]
    assert raws["forest_tilted"]["vs_level_median_deg"] <= 0.5
    checks = {c["name"]: c["status"] for c in report["acceptance"] if c["name"].startswith("forest")}
    assert len(checks) == 5 and set(checks.values()) == {"PASS"}, checks
