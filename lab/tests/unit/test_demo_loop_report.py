"""The closed loop's acceptance checks and table, on hand-made run metrics: each check passes on
the figures it asks for, fails on the ones it must refuse, and is skipped when its run was not made."""

from __future__ import annotations

from slopemap_lab.demo.report import loop_acceptance, loop_table


def _runs(**changes):
    runs = {
        "test6-ignored": {"scene": "test6", "reached": True, "lethal_truth_cells_entered": 26, "max_height_m": 2.49,
                          "replan_rate_hz": 2.5, "path_length_m": 23.4},
        "test6-cost": {"scene": "test6", "reached": True, "end": "reached the goal", "lethal_truth_cells_entered": 0,
                       "path_length_m": 38.8, "replan_rate_hz": 2.5, "time_to_goal_s": 14.2},
        "hillside-lethal16.7": {"scene": "hillside", "reached": False, "end": "no path for 3 s", "path_length_m": 0.0,
                                "replans": 7, "no_path_replans": 6, "replan_rate_hz": 2.5},
        "hillside-lethal25": {"scene": "hillside", "reached": True, "max_roll_deg": 16.6, "replan_rate_hz": 2.5},
        "hillside-headings": {"scene": "hillside", "reached": True, "max_roll_deg": 10.6, "max_pitch_deg": 19.9,
                              "replan_rate_hz": 2.5},
    }
    for key, value in changes.items():
        run, field = key.split("__")
        runs[run.replace("_", "-")][field] = value
    return runs


def _status(checks):
    return {c.name.split(":")[0]: c.status for c in checks}


def test_the_runs_that_do_what_the_paper_and_the_issue_say_pass():
    checks = loop_acceptance(_runs())
    assert [c.status for c in checks] == ["PASS", "PASS", "PASS", "PASS", "INFO", "PASS"]


def test_a_slopes_ignored_run_that_went_round_fails_the_crossing_check():
    s = _status(loop_acceptance(_runs(test6_ignored__lethal_truth_cells_entered=0, test6_ignored__max_height_m=0.0)))
    assert s["test6 (a) slopes ignored"] == "FAIL"


def test_entering_one_lethal_cell_or_missing_the_goal_fails_the_cost_run():
    name = "test6 (b) the service's cost"
    assert _status(loop_acceptance(_runs(test6_cost__lethal_truth_cells_entered=1)))[name] == "FAIL"
    assert _status(loop_acceptance(_runs(test6_cost__reached=False)))[name] == "FAIL"


def test_the_heading_aware_run_must_stay_within_the_roll_limit_and_the_permissive_one_must_not():
    s = _status(loop_acceptance(_runs(hillside_headings__max_roll_deg=12.5, hillside_lethal25__max_roll_deg=11.0)))
    assert s["hillside heading-aware"] == "FAIL" and s["hillside isotropic lethal 25"] == "FAIL"


def test_a_slow_replanner_fails_and_a_missing_run_is_skipped():
    runs = _runs(test6_cost__replan_rate_hz=0.8)
    del runs["hillside-headings"]
    s = _status(loop_acceptance(runs))
    assert s["closed loop"] == "FAIL" and s["hillside heading-aware"] == "SKIP"
    assert loop_acceptance({}) == []


def test_the_table_has_a_row_per_run_and_says_unknown_as_a_dash():
    text = loop_table(_runs()).splitlines()
    assert text[0].split()[:3] == ["run", "reached", "time"] and len(text) == 2 + 5
    row = next(line for line in text if line.startswith("hillside-lethal16.7")).split()
    assert row[1] == "no" and row[2] == "-"
