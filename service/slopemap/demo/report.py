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
from collections.abc import Mapping, Sequence
from typing import Any

#: The vegetation filter must remove at least this fraction of the false-lethal area...
MIN_REMOVED_FRACTION = 0.80
#: ... on this scene (flat ground, every slope in its cloud is vegetation).
REMOVAL_SCENE = "vegetation"
#: ... while losing at most this fraction of true-lethal recall (relative: 1 - on / off) ...
MAX_RECALL_LOSS = 0.05
#: ... on these scenes: real lethal slopes with vegetation, where the paper (tests 2 and 3) reports the
#: filter keeping the true slopes. The cluttered scene (test 4) has vegetation growing up a real lethal
#: flank on purpose, the filter's documented limit; its recall loss is reported, not checked.
RECALL_SCENES = ("slopes", "berms")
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
    f"tests 2 and 3) that was run and whose scored disc holds >= {MIN_AREA_FOR_RECALL_M2:g} m^2 of known "
    f"true-lethal cells and >= {MIN_AREA_FOR_RECALL_M2:g} m^2 of canopy, the relative loss of lethal recall "
    f"1 - recall(filter on) / recall(filter off) <= {MAX_RECALL_LOSS:.0%}, recall over the known cells of the "
    "disc; other scenes' recall loss is reported as INFO (the cluttered scene grows vegetation up a real lethal "
    "flank, the filter's documented limit, paper test 4). "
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
            status = "PASS" if frac >= MIN_REMOVED_FRACTION else "FAIL"
            checks.append(Check(name, status, f"removed {frac:.1%} ({off:.2f} m^2 without the filter -> "
                                              f"{on:.2f} m^2 with it)", frac, MIN_REMOVED_FRACTION))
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
        checks.append(Check(name, status, f"recall {off:.3f} without the filter -> {on:.3f} with it "
                                          f"(loss {max(loss, 0.0):.1%})", loss,
                            MAX_RECALL_LOSS if checked else None))
    m = scenes.get(BERM_SCENE)
    name = f"{BERM_SCENE}: lethal IoU >= {MIN_BERM_IOU:g}"
    if m is None:
        checks.append(Check(name, "SKIP", f"scene '{BERM_SCENE}' not run"))
    else:
        iou = _num(m.get("lethal_iou"))
        status = "PASS" if math.isfinite(iou) and iou >= MIN_BERM_IOU else "FAIL"
        checks.append(Check(name, status, f"IoU {iou:.3f}", iou if math.isfinite(iou) else None, MIN_BERM_IOU))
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
    ("false lethal veg m2 on", "false_lethal_veg_m2", ".2f"),
    ("off", "false_lethal_veg_off_m2", ".2f"),
    ("update p50 ms", "update_ms_p50", ".1f"),
    ("p95 ms", "update_ms_p95", ".1f"),
)


def _cell(value: Any, fmt: str) -> str:
    x = _num(value)
    if not math.isfinite(x):
        return "-"
    return format(int(x), fmt) if fmt == "d" else format(x, fmt)


def table(scenes: Mapping[str, Mapping[str, Any]]) -> str:
    """The metrics of every scene as a fixed-width text table (``-`` for unknown values)."""
    rows = [[h for h, _, _ in COLUMNS]]
    for name, m in scenes.items():
        rows.append([name] + [_cell(m.get(key), fmt) for _, key, fmt in COLUMNS[1:]])
    widths = [max(len(r[i]) for r in rows) for i in range(len(COLUMNS))]
    lines = []
    for k, r in enumerate(rows):
        cells = [r[0].ljust(widths[0])] + [c.rjust(w) for c, w in zip(r[1:], widths[1:])]
        lines.append("  ".join(cells).rstrip())
        if k == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)


def json_safe(obj: Any) -> Any:
    """``obj`` with NaN and infinities replaced by None, tuples by lists (strict JSON)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if hasattr(obj, "item") and callable(obj.item):  # numpy scalars
        return json_safe(obj.item())
    return obj


def checks_json(checks: Sequence[Check]) -> list[dict[str, Any]]:
    return [json_safe(dataclasses.asdict(c)) for c in checks]
