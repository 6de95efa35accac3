"""The whole demo: every scene in turn (:class:`~slopemap_lab.demo.scene_run.SceneRun`), then the report.

Outputs in ``opts.out``: ``<scene>.png`` (service map | filter off | truth, the paper's colours),
``<scene>-headings.png`` (the allowed headings as roses, with ``core.traverse`` on),
``<scene>-loop.png`` for the closed-loop scenes (one panel per run: the map, the driven path, the
roll and pitch felt along it; :class:`~slopemap_lab.demo.loop_run.LoopRun`) and ``<run>-roses.png``
for the heading-aware run (the allowed headings it planned on),
``report.json``, ``report.txt`` (the table and acceptance lines), ``config.toml`` (the service's
configuration) and ``logs/<scene or run>-service.log``.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from slopemap import render, wire
from slopemap.config import to_toml
from slopemap_lab.demo import report
from slopemap_lab.demo.loop_run import LOOP_RUNS, LoopRun
from slopemap_lab.demo.participants import DemoError
from slopemap_lab.demo.raw_run import RawRun
from slopemap_lab.demo.scene_run import LOOP_SCENES, RAW_SCENES, STATUS_PERIOD_S, Options, SceneRun

#: Exit codes of ``slopemap demo``: a check failed, bad arguments, the service failed to start or
#: died (or a scene produced no map), interrupted.
EXIT_CHECK_FAILED, EXIT_USAGE, EXIT_SERVICE, EXIT_INTERRUPTED = 1, 2, 3, 130


@dataclasses.dataclass(frozen=True)
class Outcome:
    """How the demo ended: its exit code, the report text (None on error) and the error (None if none)."""

    code: int
    text: str | None
    error: str | None


def run_demo(scenes: Sequence[str], opts: Options, progress: Any) -> Outcome:
    """Drive ``scenes`` in turn, score each map and write the report into ``opts.out`` (which exists).

    ``progress`` is handed to each :class:`SceneRun`.
    """
    t0 = time.monotonic()
    results: dict[str, dict[str, Any]] = {}
    loops: dict[str, dict[str, Any]] = {}
    raws: dict[str, dict[str, Any]] = {}
    panels: dict[str, list[np.ndarray]] = {}  # scene -> one picture per closed-loop run so far
    settings: dict[str, Any] = {
        "scenes": scenes, "seconds": opts.seconds, "speed_mps": opts.speed_mps, "cloud_rate_hz": opts.rate_hz,
        "pose_rate_hz": opts.pose_rate_hz, "lidar": dataclasses.asdict(opts.lidar),
        "input_format": "cdr" if opts.cdr else "msgpack",
        "cloud_frame": "vehicle frame (the service places clouds with the pose interpolated at their stamp)",
        "score_radius_m": opts.radius_m, "seed": opts.seed, "status_period_s": STATUS_PERIOD_S,
        "participants": "one `slopemap serve` process per scene (peer, listening on tcp/127.0.0.1:<free port>, "
                        "multicast scouting off, keys under demo/<scene>) and the vehicle's peer session in the "
                        "demo process connected to it",
        "filter_off": "an in-process SlopeMapper with core.lethal.vegetation_filter = false, fed the same decoded "
                      "clouds and poses as the service; the service runs with the configured filter",
        "pacing": "the vehicle publishes a cloud once the service's Status shows the previous one handled, so the "
                  "service and the in-process twin map the same clouds; simulated time, not wall time",
        "cost_note": f"the ray-cast of one {opts.lidar.rings}-ring scan at {opts.lidar.azimuth_step_deg:g} deg "
                     "azimuth step costs 0.1-0.4 s here, so the demo casts 5 clouds per simulated second rather "
                     "than a real LiDAR's 10-20",
    }
    doc: dict[str, Any] = {"settings": settings,
                           "acceptance_definition": report.ACCEPTANCE_TEXT + " " + report.LOOP_ACCEPTANCE_TEXT,
                           "scenes": results, "raw_clouds": raws, "closed_loop": loops}
    error: str | None = None
    config_written = False
    jobs = [(name, None) for name in scenes if name not in LOOP_SCENES and name not in RAW_SCENES]
    jobs += [(name, "raw") for name in scenes if name in RAW_SCENES]
    jobs += [(name, spec) for name in scenes if name in LOOP_SCENES for spec in LOOP_RUNS[name]]
    try:
        for k, (name, spec) in enumerate(jobs):
            label = f"[{k + 1}/{len(jobs)}] {name if spec in (None, 'raw') else spec.name:<10}"
            if spec is None:
                job: SceneRun = SceneRun(name, opts, progress, label)
                results[name] = job.run()
            elif spec == "raw":
                job = RawRun(name, opts, progress, label)
                raws[name] = job.run()
            else:
                job = LoopRun(spec, opts, progress, label)
                loops[spec.name] = job.run()
                panels.setdefault(name, []).append(job.image)
                _write_loop_picture(opts.out, name, panels[name], [m for m in loops.values() if m["scene"] == name])
            if not config_written:
                header = ("# The configuration of the demo's services (this one served the first run, "
                          f"{job.log_name}).\n# Every scene's service has the same, with its own keys.ns = "
                          "\"demo/<scene or run>\" and zenoh.listen = [\"tcp/127.0.0.1:<free port>\"], and the "
                          "closed-loop runs' own --set items (report.json).\n"
                          "# '# <source>' = default | file | env | flag\n")
                (opts.out / "config.toml").write_text(header + to_toml(job.loaded))
                config_written = True
    except DemoError as exc:
        error = str(exc)
    except KeyboardInterrupt:
        error = "interrupted"
    doc["wall_s"] = time.monotonic() - t0
    checks = ((report.acceptance(results) if results else []) + report.raw_checks(raws)
              + report.loop_acceptance(loops) if error is None else [])
    doc["acceptance"] = report.checks_json(checks)
    doc["error"] = error
    (opts.out / "report.json").write_text(json.dumps(wire.json_safe(doc), indent=2) + "\n")
    if error is not None:
        return Outcome(EXIT_INTERRUPTED if error == "interrupted" else EXIT_SERVICE, None, error)
    text = [report.table(results), ""] if results else []
    if raws:
        text += ["raw clouds (the service segments whole scans; compared with the truth-labelled ground):",
                 report.raw_table(raws), ""]
    if loops:
        text += ["closed loop (a planner drives on the live map):", report.loop_table(loops), ""]
    text += [c.line() for c in checks]
    if results:
        mismatched = [n for n, m in results.items() if m.get("twin_slope_max_diff_deg") not in (0.0, None)
                      or m.get("twin_slope_unknown_mismatch_cells")]
        text.append("")
        text.append("filter off: in-process SlopeMapper (vegetation_filter = false) fed the same clouds and poses; "
                    + ("its slope layer equals the service's in every scene" if not mismatched
                       else f"its slope layer differs from the service's in {', '.join(mismatched)}"))
    else:
        text.append("")
    text.append(f"clouds at {opts.rate_hz:g} Hz, poses at {opts.pose_rate_hz:g} Hz, {opts.lidar.rings} rings at "
                f"{opts.lidar.azimuth_step_deg:g} deg azimuth step, {opts.speed_mps:g} m/s; scored within "
                f"{opts.radius_m:g} m of the final position; wall time {doc['wall_s']:.1f} s")
    pngs = [Path(p).name for m in results.values() for p in (m.get("png"), m.get("headings_png")) if p]
    pngs += [Path(m["png"]).name for m in raws.values() if m.get("png")]
    pngs += list(dict.fromkeys(Path(p).name for m in loops.values() for p in (m.get("png"), m.get("roses_png")) if p))
    text.append(f"wrote {opts.out}/: " + ", ".join(pngs) + ", report.json, report.txt, "
                "config.toml, logs/")
    body = "\n".join(text)
    (opts.out / "report.txt").write_text(body + "\n\nAcceptance: " + report.ACCEPTANCE_TEXT + "\n"
                                         + report.LOOP_ACCEPTANCE_TEXT + "\n")
    return Outcome(EXIT_CHECK_FAILED if any(c.failed for c in checks) else 0, body, None)


def _write_loop_picture(out: Path, scene: str, panels: list[np.ndarray], runs: list[dict[str, Any]]) -> None:
    """``<scene>-loop.png``: the scene's closed-loop runs side by side (map, driven path, roll and pitch)."""
    path = out / f"{scene}-loop.png"
    render.write_png(str(path), render.hstack_panels(panels, 8))
    for m in runs:
        m["png"] = str(path)
