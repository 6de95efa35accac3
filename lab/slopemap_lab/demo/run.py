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


@dataclasses.dataclass
class _Runs:
    """What the demo's jobs gave so far: the metrics of each scored scene, raw-cloud scene and
    closed-loop run, and the panels of each closed-loop scene's picture (one per run)."""

    scenes: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)
    raws: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)
    loops: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)
    panels: dict[str, list[np.ndarray]] = dataclasses.field(default_factory=dict)


def run_demo(scenes: Sequence[str], opts: Options, progress: Any) -> Outcome:
    """Drive ``scenes`` in turn, score each map and write the report into ``opts.out`` (which exists).

    ``progress`` is handed to each :class:`SceneRun`.
    """
    t0 = time.monotonic()
    runs = _Runs()
    doc = _document(scenes, opts, runs)
    error = _run_jobs(_jobs(scenes), opts, progress, runs)
    doc["wall_s"] = time.monotonic() - t0
    checks = _checks(runs) if error is None else []
    doc["acceptance"] = report.checks_json(checks)
    doc["error"] = error
    (opts.out / "report.json").write_text(json.dumps(wire.json_safe(doc), indent=2) + "\n")
    if error is not None:
        return Outcome(EXIT_INTERRUPTED if error == "interrupted" else EXIT_SERVICE, None, error)
    body = _report_text(runs, checks, opts, doc["wall_s"])
    (opts.out / "report.txt").write_text(body + "\n\nAcceptance: " + report.ACCEPTANCE_TEXT + "\n"
                                         + report.LOOP_ACCEPTANCE_TEXT + "\n")
    return Outcome(EXIT_CHECK_FAILED if any(c.failed for c in checks) else 0, body, None)


def _document(scenes: Sequence[str], opts: Options, runs: _Runs) -> dict[str, Any]:
    """``report.json`` before the runs: the settings, and the runs' metrics as they fill in."""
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
    return {"settings": settings, "acceptance_definition": report.ACCEPTANCE_TEXT + " " + report.LOOP_ACCEPTANCE_TEXT,
            "scenes": runs.scenes, "raw_clouds": runs.raws, "closed_loop": runs.loops}


def _jobs(scenes: Sequence[str]) -> list[tuple[str, Any]]:
    """``(scene, None | "raw" | LoopSpec)`` in the order they run: the scored scenes, the raw-cloud
    scenes, then each closed-loop scene's runs."""
    jobs: list[tuple[str, Any]] = [(name, None) for name in scenes if name not in LOOP_SCENES and name not in RAW_SCENES]
    jobs += [(name, "raw") for name in scenes if name in RAW_SCENES]
    jobs += [(name, spec) for name in scenes if name in LOOP_SCENES for spec in LOOP_RUNS[name]]
    return jobs


def _run_jobs(jobs: list[tuple[str, Any]], opts: Options, progress: Any, runs: _Runs) -> str | None:
    """Run ``jobs`` in turn into ``runs``, writing ``config.toml`` after the first; the error that
    stopped them (a :class:`DemoError`'s text, or ``"interrupted"``), or None."""
    try:
        for k, (name, spec) in enumerate(jobs):
            label = f"[{k + 1}/{len(jobs)}] {name if spec in (None, 'raw') else spec.name:<10}"
            job = _run_job(name, spec, opts, progress, label, runs)
            if k == 0:
                _write_config(opts.out, job)
    except DemoError as exc:
        return str(exc)
    except KeyboardInterrupt:
        return "interrupted"
    return None


def _run_job(name: str, spec: Any, opts: Options, progress: Any, label: str, runs: _Runs) -> SceneRun:
    """One job, its metrics kept in ``runs`` (a closed-loop run's panel too, and its scene's
    picture rewritten with it); returns the job."""
    if spec is None:
        job: SceneRun = SceneRun(name, opts, progress, label)
        runs.scenes[name] = job.run()
    elif spec == "raw":
        job = RawRun(name, opts, progress, label)
        runs.raws[name] = job.run()
    else:
        job = LoopRun(spec, opts, progress, label)
        runs.loops[spec.name] = job.run()
        runs.panels.setdefault(name, []).append(job.image)
        _write_loop_picture(opts.out, name, runs.panels[name], [m for m in runs.loops.values() if m["scene"] == name])
    return job


def _write_config(out: Path, job: SceneRun) -> None:
    """``config.toml``: the configuration the service of ``job`` (the first) loaded, with a header."""
    header = ("# The configuration of the demo's services (this one served the first run, "
              f"{job.log_name}).\n# Every scene's service has the same, with its own keys.ns = "
              "\"demo/<scene or run>\" and zenoh.listen = [\"tcp/127.0.0.1:<free port>\"], and the "
              "closed-loop runs' own --set items (report.json).\n"
              "# '# <source>' = default | file | env | flag\n")
    (out / "config.toml").write_text(header + to_toml(job.loaded))


def _checks(runs: _Runs) -> list:
    """The acceptance checks of every run."""
    return ((report.acceptance(runs.scenes) if runs.scenes else []) + report.raw_checks(runs.raws)
            + report.loop_acceptance(runs.loops))


def _report_text(runs: _Runs, checks: list, opts: Options, wall_s: float) -> str:
    """``report.txt`` (and what the demo prints): the tables, the checks, the twin, the settings."""
    results, raws, loops = runs.scenes, runs.raws, runs.loops
    text = [report.table(results), ""] if results else []
    if raws:
        text += ["raw clouds (the service segments whole scans; compared with the truth-labelled ground):",
                 report.raw_table(raws), ""]
    if loops:
        text += ["closed loop (a planner drives on the live map):", report.loop_table(loops), ""]
    text += [c.line() for c in checks]
    text += ["", _twin_line(results)] if results else [""]
    text.append(f"clouds at {opts.rate_hz:g} Hz, poses at {opts.pose_rate_hz:g} Hz, {opts.lidar.rings} rings at "
                f"{opts.lidar.azimuth_step_deg:g} deg azimuth step, {opts.speed_mps:g} m/s; scored within "
                f"{opts.radius_m:g} m of the final position; wall time {wall_s:.1f} s")
    text.append(f"wrote {opts.out}/: " + ", ".join(_pngs(runs)) + ", report.json, report.txt, "
                "config.toml, logs/")
    return "\n".join(text)


def _twin_line(results: dict[str, dict[str, Any]]) -> str:
    """Whether the filter-off twin's slope layer equals the service's, scene by scene."""
    mismatched = [n for n, m in results.items() if m.get("twin_slope_max_diff_deg") not in (0.0, None)
                  or m.get("twin_slope_unknown_mismatch_cells")]
    return ("filter off: in-process SlopeMapper (vegetation_filter = false) fed the same clouds and poses; "
            + ("its slope layer equals the service's in every scene" if not mismatched
               else f"its slope layer differs from the service's in {', '.join(mismatched)}"))


def _pngs(runs: _Runs) -> list[str]:
    """The pictures the runs wrote, by file name, each once."""
    pngs = [Path(p).name for m in runs.scenes.values() for p in (m.get("png"), m.get("headings_png")) if p]
    pngs += [Path(m["png"]).name for m in runs.raws.values() if m.get("png")]
    pngs += list(dict.fromkeys(Path(p).name for m in runs.loops.values() for p in (m.get("png"), m.get("roses_png"))
                               if p))
    return pngs


def _write_loop_picture(out: Path, scene: str, panels: list[np.ndarray], runs: list[dict[str, Any]]) -> None:
    """``<scene>-loop.png``: the scene's closed-loop runs side by side (map, driven path, roll and pitch)."""
    path = out / f"{scene}-loop.png"
    render.write_png(str(path), render.hstack_panels(panels, 8))
    for m in runs:
        m["png"] = str(path)
