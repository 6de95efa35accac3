"""The demo's report: acceptance checks, the printed table, JSON without NaN. Pure functions on
the per-scene metric dicts the demo collects (no Zenoh, no files), so they are unit-tested alone.

Per-scene metric keys used here (all optional; a missing or NaN value prints as ``-``):
``slope_rmse_deg``, ``dir_err_median_deg``, ``lethal_precision``, ``lethal_recall``,
``lethal_iou``, ``lethal_recall_filter_off``, ``false_lethal_veg_m2`` (filter on, the service),
``false_lethal_veg_off_m2`` (filter off, the in-process twin), ``veg_filter_removed_fraction``,
``true_lethal_m2``, ``canopy_m2``, ``update_ms_p50``, ``update_ms_p95``, ``frames``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from slopemap.wire import json_safe

#: The vegetation filter must remove at least this fraction of the false-lethal area...
MIN_REMOVED_FRACTION = 0.95
#: ... on this scene (flat ground, every slope in its cloud is vegetation).
REMOVAL_SCENE = "vegetation"
#: ... while losing at most this fraction of true-lethal recall (relative: 1 - on / off) ...
MAX_RECALL_LOSS = 0.01
#: ... on these scenes: real lethal slopes with vegetation (the paper's tests 2 to 4; the cluttered
#: scene grows vegetation up a real lethal flank, where the paper's rule loses 5 %).
RECALL_SCENES = ("slopes", "berms", "cluttered")
#: A scene's recall is checked only if its scored disc holds this much true-lethal and canopy area, m^2.
MIN_AREA_FOR_RECALL_M2 = 10.0
#: Lethal IoU the berm scene must reach.
MIN_BERM_IOU = 0.85
BERM_SCENE = "berms"

ACCEPTANCE_TEXT = (
    f"removal: on the '{REMOVAL_SCENE}' scene, 1 - (false-lethal area with the filter) / (false-lethal "
    f"area without it) >= {MIN_REMOVED_FRACTION:.0%}; false-lethal = lethal cells where the truth has canopy "
    "and no lethal slope, within the scoring radius of the vehicle's final position; with the filter = the "
    "service's map, without = the in-process twin (vegetation_filter = false) fed the same clouds and poses. "
    f"recall: on each of the scenes {', '.join(RECALL_SCENES)} (real lethal slopes with vegetation, the paper's "
    f"tests 2 to 4) that was run and whose scored disc holds >= {MIN_AREA_FOR_RECALL_M2:g} m^2 of known "
    f"true-lethal cells and >= {MIN_AREA_FOR_RECALL_M2:g} m^2 of canopy, the relative loss of lethal recall "
    f"1 - recall(filter on) / recall(filter off) <= {MAX_RECALL_LOSS:.0%}, recall over the known cells of the "
    "disc; other scenes' recall loss is reported as INFO, and so is the paper's vegetation rule's (a third "
    "in-process twin, core.lethal.vegetation_rule = \"paper\"). "
    f"berms: lethal IoU of the service's map on the '{BERM_SCENE}' scene >= {MIN_BERM_IOU:g}."
)


@dataclasses.dataclass(frozen=True)
class Check:
    """One acceptance check: ``status`` is ``PASS``, ``FAIL``, ``SKIP`` (scene not run) or ``INFO``
    (a figure reported beside the checks, never failing)."""

    name: str
    status: str
    detail: str
    value: float | None = None
    limit: float | None = None

    @property
    def failed(self) -> bool:
        return self.status == "FAIL"

    def line(self) -> str:
        return f"{self.status} {self.name}: {self.detail}"


def _bound(name: str, value: float, limit: float, detail: str, *, at_most: bool = False) -> Check:
    """PASS when ``value`` is finite and at least ``limit`` (at most, with ``at_most``), else FAIL."""
    ok = math.isfinite(value) and (value <= limit if at_most else value >= limit)
    return Check(name, "PASS" if ok else "FAIL", detail, value if math.isfinite(value) else None, limit)


def _num(value: Any) -> float:
    """``value`` as a float, NaN when missing or not a number."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return math.nan
    return float(value)


def recall_loss(on: Any, off: Any) -> float:
    """Relative recall loss ``1 - on / off`` (NaN when ``off`` is 0 or unknown)."""
    on, off = _num(on), _num(off)
    if not (math.isfinite(on) and math.isfinite(off)) or off <= 0:
        return math.nan
    return 1.0 - on / off


def acceptance(scenes: Mapping[str, Mapping[str, Any]]) -> list[Check]:
    """The acceptance checks over the scenes that were run (``scene -> metrics``)."""
    checks: list[Check] = []
    m = scenes.get(REMOVAL_SCENE)
    name = f"{REMOVAL_SCENE}: filter removes >= {MIN_REMOVED_FRACTION:.0%} of the false-lethal area"
    if m is None:
        checks.append(Check(name, "SKIP", f"scene '{REMOVAL_SCENE}' not run"))
    else:
        on, off = _num(m.get("false_lethal_veg_m2")), _num(m.get("false_lethal_veg_off_m2"))
        if not (math.isfinite(off) and off > 0 and math.isfinite(on)):
            checks.append(Check(name, "FAIL", "no false-lethal area without the filter, so nothing to measure "
                                              "(drive longer?)", None, MIN_REMOVED_FRACTION))
        else:
            frac = 1.0 - on / off
            checks.append(_bound(name, frac, MIN_REMOVED_FRACTION, f"removed {frac:.1%} ({off:.2f} m^2 without "
                                 f"the filter -> {on:.2f} m^2 with it)"))
    def has_both(m: Mapping[str, Any]) -> bool:
        return (_num(m.get("true_lethal_m2")) >= MIN_AREA_FOR_RECALL_M2
                and _num(m.get("canopy_m2")) >= MIN_AREA_FOR_RECALL_M2)

    eligible = [s for s in RECALL_SCENES if s in scenes and has_both(scenes[s])]
    if not eligible:
        checks.append(Check(f"recall: filter loses <= {MAX_RECALL_LOSS:.0%} of true-lethal recall", "SKIP",
                            f"none of {', '.join(RECALL_SCENES)} run with >= {MIN_AREA_FOR_RECALL_M2:g} m^2 of "
                            "true lethal and of canopy"))
    for s in RECALL_SCENES:
        if s in scenes and s not in eligible and eligible:
            checks.append(Check(f"{s}: filter loses <= {MAX_RECALL_LOSS:.0%} of true-lethal recall", "SKIP",
                                f"less than {MIN_AREA_FOR_RECALL_M2:g} m^2 of true lethal or of canopy scored"))
    for s in [*eligible, *(s for s, m in scenes.items() if s not in RECALL_SCENES and has_both(m))]:
        m = scenes[s]
        on, off = _num(m.get("lethal_recall")), _num(m.get("lethal_recall_filter_off"))
        loss = recall_loss(on, off)
        checked = s in eligible
        name = (f"{s}: filter loses <= {MAX_RECALL_LOSS:.0%} of true-lethal recall" if checked
                else f"{s}: true-lethal recall lost to the filter (reported, not checked)")
        if not math.isfinite(loss):
            checks.append(Check(name, "FAIL" if checked else "INFO", f"recall unknown (on {on}, off {off})",
                                None, MAX_RECALL_LOSS if checked else None))
            continue
        status = ("PASS" if loss <= MAX_RECALL_LOSS else "FAIL") if checked else "INFO"
        paper = _num(m.get("lethal_recall_paper_filter"))
        paper_text = (f"; the paper's rule {paper:.3f} (loss {max(recall_loss(paper, off), 0.0):.1%})"
                      if math.isfinite(paper) else "")
        checks.append(Check(name, status, f"recall {off:.3f} without the filter -> {on:.3f} with it "
                                          f"(loss {max(loss, 0.0):.1%}){paper_text}", loss,
                            MAX_RECALL_LOSS if checked else None))
    m = scenes.get(BERM_SCENE)
    name = f"{BERM_SCENE}: lethal IoU >= {MIN_BERM_IOU:g}"
    if m is None:
        checks.append(Check(name, "SKIP", f"scene '{BERM_SCENE}' not run"))
    else:
        iou = _num(m.get("lethal_iou"))
        checks.append(_bound(name, iou, MIN_BERM_IOU, f"IoU {iou:.3f}"))
    return checks


#: (header, metric key, format) of the printed table.
COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("scene", "", ""),
    ("frames", "frames", "d"),
    ("slope RMSE deg", "slope_rmse_deg", ".2f"),
    ("dir err deg", "dir_err_median_deg", ".2f"),
    ("lethal P", "lethal_precision", ".3f"),
    ("lethal R", "lethal_recall", ".3f"),
    ("lethal IoU", "lethal_iou", ".3f"),
    ("R filter off", "lethal_recall_filter_off", ".3f"),
    ("R paper rule", "lethal_recall_paper_filter", ".3f"),
    ("false lethal veg m2 on", "false_lethal_veg_m2", ".2f"),
    ("off", "false_lethal_veg_off_m2", ".2f"),
    ("update p50 ms", "update_ms_p50", ".1f"),
    ("p95 ms", "update_ms_p95", ".1f"),
)


def _cell(value: Any, fmt: str) -> str:
    """One table cell: ``b`` yes/no, ``d`` an integer, else a float format; ``-`` when unknown."""
    if fmt == "b":
        return "yes" if value else "no"
    x = _num(value)
    if not math.isfinite(x):
        return "-"
    return format(int(x), fmt) if fmt == "d" else format(x, fmt)


def _table(columns: Sequence[tuple[str, str, str]], items: Mapping[str, Mapping[str, Any]]) -> str:
    """``items`` (name -> metrics) as a fixed-width table of ``columns`` (header, key, format),
    the first column the name."""
    rows = [[h for h, _, _ in columns]]
    for name, m in items.items():
        rows.append([name] + [_cell(m.get(key), fmt) for _, key, fmt in columns[1:]])
    return _fixed(rows)


def table(scenes: Mapping[str, Mapping[str, Any]]) -> str:
    """The metrics of every scene as a fixed-width text table (``-`` for unknown values)."""
    return _table(COLUMNS, scenes)


def _fixed(rows: list[list[str]]) -> str:
    """Rows of cells as a text table: the first row a header, then a rule; the first column left-aligned."""
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = []
    for k, r in enumerate(rows):
        cells = [r[0].ljust(widths[0])] + [c.rjust(w) for c, w in zip(r[1:], widths[1:])]
        lines.append("  ".join(cells).rstrip())
        if k == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)


def checks_json(checks: Sequence[Check]) -> list[dict[str, Any]]:
    return [json_safe(dataclasses.asdict(c)) for c in checks]


# ---------------------------------------------------------------------------------------------
# The closed loop (per-run metric dicts of :class:`slopemap_lab.demo.loop_run.LoopRun`)

#: Test 6 (a): the path over the berm climbs at least this share of its 2.5 m height.
BERM_CROSS_HEIGHT_M = 1.25
#: The hillside's vehicle may roll at most this much, deg.
HILLSIDE_MAX_ROLL_DEG = 12.0
#: Every run replans at least this often, per simulated second.
MIN_REPLAN_HZ = 1.0

LOOP_ACCEPTANCE_TEXT = (
    "closed loop: test6 (a) slopes ignored: the driven path crosses the berm (it enters lethal-truth cells and "
    f"climbs >= {BERM_CROSS_HEIGHT_M:g} m); test6 (b) the service's cost: the vehicle reaches the goal and enters "
    "0 lethal-truth cells (slope > 16.7 deg, under the vehicle's centre); hillside heading-aware: reaches the goal "
    f"with the largest roll felt <= {HILLSIDE_MAX_ROLL_DEG:g} deg, while the isotropic run with lethal raised to "
    f"25 deg rolls more than that; every run replans >= {MIN_REPLAN_HZ:g} Hz of simulated time."
)


def _run_check(loops: Mapping[str, Mapping[str, Any]], run: str, name: str,
               verdict: Callable[[Mapping[str, Any]], tuple[bool, str]]) -> Check:
    """``verdict(metrics) -> (passed, detail)`` on run ``run``, SKIP when it was not run."""
    m = loops.get(run)
    if m is None:
        return Check(name, "SKIP", f"run '{run}' not run")
    passed, detail = verdict(m)
    return Check(name, "PASS" if passed else "FAIL", detail)


def _crossed(m: Mapping[str, Any]) -> tuple[bool, str]:
    cells, height = _num(m.get("lethal_truth_cells_entered")), _num(m.get("max_height_m"))
    return (cells > 0 and height >= BERM_CROSS_HEIGHT_M,
            f"{cells:.0f} lethal-truth cells entered, climbed to {height:.2f} m, max slope under the footprint "
            f"{_num(m.get('max_true_slope_under_footprint_deg')):.1f} deg")


def _round_safely(m: Mapping[str, Any]) -> tuple[bool, str]:
    cells = _num(m.get("lethal_truth_cells_entered"))
    return (bool(m.get("reached")) and cells == 0,
            f"{m.get('end')}, {cells:.0f} lethal-truth cells entered, {_num(m.get('path_length_m')):.1f} m driven")


def _within_roll(m: Mapping[str, Any]) -> tuple[bool, str]:
    roll = _num(m.get("max_roll_deg"))
    return (bool(m.get("reached")) and roll <= HILLSIDE_MAX_ROLL_DEG,
            f"{m.get('end')}, max roll {roll:.1f} deg, max pitch {_num(m.get('max_pitch_deg')):.1f} deg")


def _past_roll(m: Mapping[str, Any]) -> tuple[bool, str]:
    roll = _num(m.get("max_roll_deg"))
    return roll > HILLSIDE_MAX_ROLL_DEG, f"{m.get('end')}, max roll {roll:.1f} deg"


def loop_acceptance(loops: Mapping[str, Mapping[str, Any]]) -> list[Check]:
    """The closed-loop checks over the runs that were made (``run -> metrics``); none when none ran."""
    if not loops:
        return []
    checks = []
    scenes = {m.get("scene") for m in loops.values()}
    lim = HILLSIDE_MAX_ROLL_DEG
    if "test6" in scenes:
        checks.append(_run_check(loops, "test6-ignored", "test6 (a) slopes ignored: the path crosses the berm",
                                 _crossed))
        checks.append(_run_check(loops, "test6-cost", "test6 (b) the service's cost: round the berm to the goal",
                                 _round_safely))
    if "hillside" in scenes:
        checks.append(_run_check(loops, "hillside-headings",
                                 f"hillside heading-aware: goal reached, roll <= {lim:g} deg", _within_roll))
        checks.append(_run_check(loops, "hillside-lethal25", f"hillside isotropic lethal 25: rolls > {lim:g} deg",
                                 _past_roll))
        m = loops.get("hillside-lethal16.7")
        if m is not None:
            checks.append(Check("hillside isotropic lethal 16.7: what the planner did", "INFO",
                                f"{m.get('end')}, {_num(m.get('path_length_m')):.1f} m driven, "
                                f"{_num(m.get('no_path_replans')):.0f} of {_num(m.get('replans')):.0f} replans "
                                "found no path"))
    rates = {n: _num(m.get("replan_rate_hz")) for n, m in loops.items()}
    low = [n for n, v in rates.items() if not v >= MIN_REPLAN_HZ]
    checks.append(Check(f"closed loop: every run replans >= {MIN_REPLAN_HZ:g} Hz", "FAIL" if low else "PASS",
                        ", ".join(f"{n} {v:.1f} Hz" for n, v in rates.items())))
    return checks


#: (header, metric key, format) of the closed-loop table.
LOOP_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("run", "", ""),
    ("reached", "reached", "b"),
    ("time s", "time_to_goal_s", ".1f"),
    ("path m", "path_length_m", ".1f"),
    ("lethal cells", "lethal_truth_cells_entered", "d"),
    ("max slope deg", "max_true_slope_under_footprint_deg", ".1f"),
    ("max roll", "max_roll_deg", ".1f"),
    ("max pitch", "max_pitch_deg", ".1f"),
    ("replans", "replans", "d"),
    ("no path", "no_path_replans", "d"),
    ("plan ms p50", "planning_ms_p50", ".0f"),
)


def loop_table(loops: Mapping[str, Mapping[str, Any]]) -> str:
    """The closed-loop runs as a fixed-width table (``-`` for unknown values)."""
    return _table(LOOP_COLUMNS, loops)


# ---------------------------------------------------------------------------------------------
# Raw clouds (metric dicts of :class:`slopemap_lab.demo.raw_run.RawRun`)

#: The raw-cloud goals, against the same drive's map from truth-labelled ground clouds.
MAX_RAW_SLOPE_RMSE_DEG = 0.2
MIN_RAW_LETHAL_IOU = 0.97
#: Under a canopy: the share of the cells whose ground the LiDAR saw (within 20 m) that the map
#: knows, its median slope error there, and a tilted mount's median difference from a level one.
MIN_SEEN_KNOWN_FRACTION = 0.8
MAX_SEEN_SLOPE_MEDIAN_ERR_DEG = 1.5
MAX_TILTED_VS_LEVEL_DEG = 0.5


def raw_checks(raws: Mapping[str, Mapping[str, Any]]) -> list[Check]:
    """Per raw-cloud scene: slope RMSE and lethal IoU against the truth-labelled map, and no object
    cell mapped as a lethal slope or as free ground; the terrain figures ride along in the detail."""
    out = []
    for name, m in raws.items():
        if "ground_seen_known_fraction" in m:
            out += _forest_checks(name, m)
            continue
        rmse, iou = _num(m.get("raw_vs_labels_slope_rmse_deg")), _num(m.get("raw_vs_labels_lethal_iou"))
        out.append(_bound(f"{name}: raw-cloud slope RMSE <= {MAX_RAW_SLOPE_RMSE_DEG} deg vs truth-labelled", rmse,
                          MAX_RAW_SLOPE_RMSE_DEG,
                          f"{rmse:.2f} deg ({_num(m.get('raw_vs_labels_slope_rmse_far_deg')):.2f} beyond 1.5 m of "
                          f"objects); against the terrain {_num(m.get('terrain_slope_rmse_deg_raw')):.2f} deg, the "
                          f"truth-labelled map {_num(m.get('terrain_slope_rmse_deg_labels')):.2f}", at_most=True))
        out.append(_bound(f"{name}: raw-cloud lethal IoU >= {MIN_RAW_LETHAL_IOU} vs truth-labelled", iou,
                          MIN_RAW_LETHAL_IOU, f"IoU {iou:.3f}"))
        seen = int(_num(m.get("object_cells_seen")))
        lethal, free = int(_num(m.get("object_cells_lethal_slope"))), int(_num(m.get("object_cells_free")))
        out.append(Check(f"{name}: no object cell a lethal slope or free", "PASS" if seen and not lethal + free
                         else "FAIL", f"of {seen} object cells seen, {int(_num(m.get('object_cells_obstacle')))} "
                         f"obstacles, {lethal} lethal slopes, {free} free"))
    return out


def _forest_checks(name: str, m: Mapping[str, Any]) -> list[Check]:
    """Under trees: the seen ground known and right, and a tilted mount's slopes as a level one's."""
    known, err = _num(m.get("ground_seen_known_fraction")), _num(m.get("terrain_slope_median_err_deg"))
    out = [_bound(f"{name}: the map knows >= {MIN_SEEN_KNOWN_FRACTION:.0%} of the cells whose ground the LiDAR "
                  "saw within 20 m", known, MIN_SEEN_KNOWN_FRACTION,
                  f"{known:.1%} of {int(_num(m.get('ground_seen_cells')))} cells"),
           _bound(f"{name}: slope median error there <= {MAX_SEEN_SLOPE_MEDIAN_ERR_DEG} deg", err,
                  MAX_SEEN_SLOPE_MEDIAN_ERR_DEG, f"{err:.2f} deg against the terrain", at_most=True)]
    if "vs_level_median_deg" in m:
        diff = _num(m.get("vs_level_median_deg"))
        out.append(_bound(f"{name}: slopes within {MAX_TILTED_VS_LEVEL_DEG} deg (median) of the level mount's",
                          diff, MAX_TILTED_VS_LEVEL_DEG, f"{diff:.2f} deg", at_most=True))
    return out


#: (header, metric key, format) of the raw-cloud table.
RAW_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("scene", "", ""),
    ("frames", "frames", "d"),
    ("RMSE vs labels deg", "raw_vs_labels_slope_rmse_deg", ".2f"),
    ("beyond 1.5 m", "raw_vs_labels_slope_rmse_far_deg", ".2f"),
    ("lethal IoU", "raw_vs_labels_lethal_iou", ".3f"),
    ("terrain RMSE raw", "terrain_slope_rmse_deg_raw", ".2f"),
    ("labels", "terrain_slope_rmse_deg_labels", ".2f"),
    ("object cells", "object_cells_seen", "d"),
    ("obstacle", "object_cells_obstacle", "d"),
    ("lethal slope", "object_cells_lethal_slope", "d"),
    ("free", "object_cells_free", "d"),
    ("update p50 ms", "update_ms_p50", ".1f"),
)


def raw_table(raws: Mapping[str, Mapping[str, Any]]) -> str:
    """The raw-cloud scenes as a fixed-width table."""
    return _table(RAW_COLUMNS, raws)
