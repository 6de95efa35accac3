"""The paper's Test 6 closed loop as a user runs it (`slopemap demo --scenes test6`, a lighter LiDAR):
the service maps while the vehicle drives, the planner replans on the costmap it receives over
Zenoh, and the vehicle goes over the berm with slopes ignored and round it with the service's cost."""

from __future__ import annotations

import json

import cv2
from test_demo_run import run_demo


def test_with_the_slope_cost_the_vehicle_goes_round_the_berm_and_without_it_over(tmp_path):
    proc = run_demo(tmp_path, "--scenes", "test6", "--rings", "32", "--azimuth-step", "0.8", timeout=120.0)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    ignored, cost = report["closed_loop"]["test6-ignored"], report["closed_loop"]["test6-cost"]
    # (a) straight through: over the crest, on lethal ground
    assert ignored["reached"] and ignored["lethal_truth_cells_entered"] > 0 and ignored["max_height_m"] > 2.0
    # (b) round: a longer way, never on a lethal cell, never a move refused for one
    assert cost["reached"] and cost["lethal_truth_cells_entered"] == 0 and cost["refused_moves"] == 0
    assert cost["path_length_m"] > ignored["path_length_m"] + 8.0
    for run in (ignored, cost):
        assert run["replan_rate_hz"] >= 1.0 and run["no_path_replans"] == 0
        assert run["costmaps_received"] > 0 and run["service"]["exit_code"] == 0
    assert [c["status"] for c in report["acceptance"]] == ["PASS", "PASS", "PASS"]
    picture = cv2.imread(str(tmp_path / "out" / "test6-loop.png"))
    assert picture is not None and picture.shape[1] > 2 * 400
    assert "test6-cost" in proc.stdout and "PASS test6 (b)" in proc.stdout
