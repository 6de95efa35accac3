"""The vegetation filter's trade-off: false-lethal area removed against true-lethal recall kept.

Each scene is ray-cast once (the demo's LiDAR, 5 clouds a simulated second, the whole path) and
the same clouds go through one mapper per filter variant: off, the paper's rule at two alignment
limits, and the residual rule over k = ``vegetation_height_per_roughness_m``. Per scene and
variant: the lethal recall, its relative loss to the filter (1 - on / off) on the scenes with
real slopes, and the fraction of the false-lethal area under vegetation the filter removes.
No timing: the figures are accuracy, from the simulator's truth.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from slopemap import compiled
from slopemap_lab.bench.common import Result
from slopemap.core.mapper import SlopeMapper
from slopemap.core.params import CoreParams
from slopemap_lab.sim.drive import Drive
from slopemap_lab.sim.lidar import LidarOptions
from slopemap_lab.sim.run import score
from slopemap_lab.sim.scenes import get_scene

#: Scenes with real lethal slopes (recall loss measured) and the scene of vegetation on flat ground.
SLOPE_SCENES = ("slopes", "berms", "cluttered")
VEGETATION_SCENE = "vegetation"
#: The goals: recall lost on every slope scene, and removed on the vegetation scene.
MAX_LOSS, MIN_REMOVED = 0.01, 0.95
K_VALUES = (0.5, 0.8, 1.0, 1.2, 1.5)


def variants() -> dict[str, CoreParams]:
    """Filter variant name -> the core's parameters (defaults but for the filter)."""
    base = CoreParams()

    def lethal(**kw: object) -> CoreParams:
        return dataclasses.replace(base, lethal=dataclasses.replace(base.lethal, **kw))

    out = {"off": lethal(vegetation_filter=False)}
    for align in (45.0, 30.0):
        out[f"paper, align {align:g}"] = lethal(vegetation_rule="paper", alignment_max_deg=align)
    for k in K_VALUES:
        out[f"residual k={k:g}"] = lethal(vegetation_rule="residual", vegetation_height_per_roughness_m=k)
    return out


def sweep(scenes: Sequence[str], *, seconds: float | None = None) -> dict[str, dict[str, dict[str, float]]]:
    """``scene -> variant -> {lethal_recall, lethal_precision, false_lethal_veg_m2}``."""
    params = variants()
    out: dict[str, dict[str, dict[str, float]]] = {}
    for name in scenes:
        scene = get_scene(name)
        drive = Drive(scene, speed_mps=3.0, lidar=LidarOptions(azimuth_step_deg=0.4), lidar_rate_hz=5.0)
        mappers = {v: SlopeMapper(p, compiled.KERNELS) for v, p in params.items()}
        snaps = {}
        for frame in drive.frames(seconds):  # one ray cast, every variant
            for v, m in mappers.items():
                snaps[v] = m.update(frame.xyz, frame.roughness, frame.pose)
        scores = {v: score(snaps[v], scene, params[v]) for v in params}
        out[name] = {v: {k: s[k] for k in ("lethal_recall", "lethal_precision", "false_lethal_veg_m2")}
                     for v, s in scores.items()}
    return out


def figures(table: dict[str, dict[str, dict[str, float]]]) -> dict[str, dict[str, float]]:
    """Per variant: ``loss_<scene>`` (relative recall loss), ``worst_loss``, ``removed`` (vegetation
    scene), ``removed_<scene>`` (false-lethal removed on each scene that had some) and
    ``removed_all`` (the false-lethal area of every scene together)."""
    out: dict[str, dict[str, float]] = {}
    for v in next(iter(table.values())):
        if v == "off":
            continue
        f: dict[str, float] = {}
        for scene, runs in table.items():
            on, off = runs[v], runs["off"]
            if scene in SLOPE_SCENES and off["lethal_recall"] > 0:
                f[f"loss_{scene}"] = 1.0 - on["lethal_recall"] / off["lethal_recall"]
            if off["false_lethal_veg_m2"] > 0:
                f[f"removed_{scene}"] = 1.0 - on["false_lethal_veg_m2"] / off["false_lethal_veg_m2"]
        losses = [f[k] for k in f if k.startswith("loss_")]
        f["worst_loss"] = max(losses) if losses else math.nan
        f["removed"] = f.get(f"removed_{VEGETATION_SCENE}", math.nan)
        off_m2 = sum(runs["off"]["false_lethal_veg_m2"] for runs in table.values())
        on_m2 = sum(runs[v]["false_lethal_veg_m2"] for runs in table.values())
        f["removed_all"] = 1.0 - on_m2 / off_m2 if off_m2 > 0 else math.nan
        out[v] = f
    return out


def plot(figs: dict[str, dict[str, float]], path: Path) -> None:
    """The trade-off as a scatter per variant: worst recall loss (x) against the false-lethal area
    removed over all four scenes (y); the vegetation scene's own removal is in each label."""
    w, h, left, bottom, top, right = 720, 460, 70, 70, 40, 20
    img = np.full((h, w, 3), 255, np.uint8)
    finite = [f for f in figs.values() if math.isfinite(f["worst_loss"]) and math.isfinite(f["removed_all"])]
    x_max = 0.01 * (math.ceil(100 * max([0.04, *(f["worst_loss"] for f in finite)])) + 1)
    y_min = 0.01 * (math.floor(100 * min([0.99, *(f["removed_all"] for f in finite)])) - 1)

    def px(loss: float, removed: float) -> tuple[int, int]:
        x = left + loss / x_max * (w - left - right)
        y = top + (1.0 - (removed - y_min) / (1.0 - y_min)) * (h - top - bottom)
        return int(round(x)), int(round(y))

    font = cv2.FONT_HERSHEY_SIMPLEX
    for t in np.arange(0.0, x_max + 1e-9, 0.01):
        x, _ = px(t, y_min)
        cv2.line(img, (x, top), (x, h - bottom), (225, 225, 225), 1)
        cv2.putText(img, f"{t:.0%}", (x - 10, h - bottom + 16), font, 0.35, (0, 0, 0), 1, cv2.LINE_AA)
    for t in np.arange(y_min, 1.0 + 1e-9, 0.01):
        _, y = px(0.0, t)
        cv2.line(img, (left, y), (w - right, y), (225, 225, 225), 1)
        cv2.putText(img, f"{t:.0%}", (left - 40, y + 4), font, 0.35, (0, 0, 0), 1, cv2.LINE_AA)
    x1, _ = px(MAX_LOSS, y_min)
    cv2.line(img, (x1, top), (x1, h - bottom), (0, 150, 0), 1)
    cv2.putText(img, "goal: loss <= 1%", (x1 + 4, h - bottom - 8), font, 0.38, (0, 120, 0), 1, cv2.LINE_AA)
    cv2.rectangle(img, (left, top), (w - right, h - bottom), (0, 0, 0), 1)
    for i, (v, f) in enumerate(figs.items()):
        if f not in finite:
            continue
        x, y = px(f["worst_loss"], f["removed_all"])
        colour = (40, 40, 220) if v.startswith("paper") else (200, 110, 0)
        cv2.circle(img, (x, y), 5, colour, -1, cv2.LINE_AA)
        label = v.replace("residual ", "").replace(", align ", " ") + (" deg" if v.startswith("paper") else "")
        cv2.putText(img, label, (x - 20, y + (-10, 18)[i % 2]), font, 0.38, colour, 1, cv2.LINE_AA)
    on_veg = ", ".join(f"{v.replace('residual ', '')} {f['removed']:.1%}" for v, f in figs.items())
    cv2.putText(img, "removed on the vegetation scene alone: " + on_veg, (8, h - 30), font, 0.3, (0, 0, 0), 1,
                cv2.LINE_AA)
    cv2.putText(img, "vegetation filter variants: false-lethal area removed (vegetation, slopes, berms, cluttered) "
                "vs worst recall loss", (8, 20), font, 0.38, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, "true-lethal recall lost to the filter, worst of slopes, berms, cluttered (red: paper's rule, "
                "blue: residual, k m per roughness)", (8, h - 10),
                font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.imwrite(str(path), img, [cv2.IMWRITE_PNG_COMPRESSION, 9])


def run(*, quick: bool = False, plots: str | None = None) -> list[Result]:
    compiled.warm_up()
    table = sweep((VEGETATION_SCENE, *SLOPE_SCENES), seconds=4.0 if quick else None)
    figs = figures(table)
    if plots:
        plot(figs, Path(plots) / "vegetation-tradeoff.png")
    results = []
    for v, f in figs.items():
        meets = f["worst_loss"] <= MAX_LOSS and f["removed"] >= MIN_REMOVED
        extra = {k: round(val, 4) for k, val in f.items() if math.isfinite(val)}
        results.append(Result(f"vegetation[{v}]", None, None, None, None,
                              f"loss <= {MAX_LOSS:.0%}, removed >= {MIN_REMOVED:.0%}: {'met' if meets else 'not met'}",
                              extra))
    return results
