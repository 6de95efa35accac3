"""`slopemap health` and `slopemap snapshot` against a running service."""

from __future__ import annotations

import json
import subprocess
import sys

import cv2

import svc
from slopemap import wire


def _tool(*args: str, timeout: float = 30.0) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "slopemap.cli", *args, "--set", f"zenoh.overrides={svc.NO_SCOUTING}"]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=svc.service_env(), cwd=str(svc.REPO))


def test_health_and_snapshot(service, tmp_path):
    proc, session = service("--set", "publish.status_period_s=0.2")
    listen = [a for a in proc.proc.args if a.startswith("tcp/")][0]

    ok = _tool("health", "--connect", listen, "--timeout", "5", "--status")
    assert ok.returncode == 0, ok.stderr
    status = json.loads(ok.stdout)
    assert status["schema"] == "slopemap.Status/1"

    missing = _tool("health", "--connect", listen, "--ns", "nobody", "--timeout", "1")
    assert missing.returncode == 1
    assert "no service alive" in missing.stderr

    refused = _tool("snapshot", "--connect", listen, "--timeout", "3")
    assert refused.returncode == 1 and "no map yet" in refused.stderr

    xyz = svc.ramp_cloud(step_m=0.15)
    svc.put_scan(session, "robot", xyz)
    assert svc.wait_for(lambda: any(r.ok for r in svc.get_latest(session, "robot/slope_map/latest", "layers=cost")),
                        timeout=10)

    png, raw = tmp_path / "map.png", tmp_path / "map.msgpack"
    snap = _tool("snapshot", "--connect", listen, "--out", str(png), "--raw", str(raw))
    assert snap.returncode == 0, snap.stderr
    assert "seq 1" in snap.stdout
    image = cv2.imread(str(png))
    assert image is not None and image.shape[0] >= 167 * 4
    gm = wire.decode_gridmap(raw.read_bytes())
    assert gm.seq == 1 and "slope" in gm.layers

    some = _tool("snapshot", "--connect", listen, "--layers", "cost,slope", "--raw", str(raw))
    assert some.returncode == 0, some.stderr
    assert set(wire.decode_gridmap(raw.read_bytes()).layers) == {"cost", "slope"}
    bad = _tool("snapshot", "--connect", listen, "--layers", "nope")
    assert bad.returncode == 1 and "unknown layer 'nope'" in bad.stderr

    roses = tmp_path / "roses.png"
    drawn = _tool("snapshot", "--connect", listen, "--out", str(roses), "--roses", "6")
    assert drawn.returncode == 0, drawn.stderr
    assert cv2.imread(str(roses)) is not None
    no_headings = _tool("snapshot", "--connect", listen, "--layers", "slope", "--out", str(roses), "--roses")
    assert no_headings.returncode == 2 and "--roses needs the headings_blocked layer" in no_headings.stderr
    assert proc.stop() == 0
