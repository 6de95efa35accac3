"""`slopemap health` and `slopemap snapshot` against a running service."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time

import cv2
import msgpack
import numpy as np

import svc
from slopemap import render, wire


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
    gm = wire.decode_grid_map_msgpack(raw.read_bytes())
    assert gm.seq == 1 and "slope" in gm.layers

    some = _tool("snapshot", "--connect", listen, "--layers", "cost,slope", "--raw", str(raw))
    assert some.returncode == 0, some.stderr
    assert set(wire.decode_grid_map_msgpack(raw.read_bytes()).layers) == {"cost", "slope"}
    bad = _tool("snapshot", "--connect", listen, "--layers", "nope")
    assert bad.returncode == 1 and "unknown layer 'nope'" in bad.stderr

    roses = tmp_path / "roses.png"
    drawn = _tool("snapshot", "--connect", listen, "--out", str(roses), "--roses", "6")
    assert drawn.returncode == 0, drawn.stderr
    assert cv2.imread(str(roses)) is not None
    no_headings = _tool("snapshot", "--connect", listen, "--layers", "slope", "--out", str(roses), "--roses")
    assert no_headings.returncode == 2 and "--roses needs the headings_blocked layer" in no_headings.stderr
    assert proc.stop() == 0


def _mapped_service(service, *extra: str):
    """A service that has mapped one ramp scan, and its listen endpoint."""
    proc, session = service(*extra)
    listen = [a for a in proc.proc.args if a.startswith("tcp/")][0]
    svc.put_scan(session, "robot", svc.ramp_cloud(step_m=0.15))
    assert svc.wait_for(lambda: any(r.ok for r in svc.get_latest(session, "robot/slope_map/latest", "layers=cost")),
                        timeout=10)
    return proc, listen


def _black_run(row: np.ndarray) -> int:
    """Length of the longest run of black pixels in one image row."""
    black = np.all(row == 0, axis=1).astype(int)
    edges = np.diff(np.concatenate([[0], black, [0]]))
    starts, ends = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]
    return int((ends - starts).max()) if starts.size else 0


def test_snapshot_says_the_maps_age_and_that_it_is_fresh(service):
    _, listen = _mapped_service(service, "--set", "publish.stale_after_s=30")
    snap = _tool("snapshot", "--connect", listen, "--layers", "slope")
    assert snap.returncode == 0, snap.stderr
    age = re.search(r"; age (\d+\.\d) s \(fresh\);", snap.stdout)
    assert age and 0.0 <= float(age.group(1)) < 30.0, snap.stdout


def test_snapshot_says_when_the_map_is_stale(service):
    _, listen = _mapped_service(service, "--set", "publish.stale_after_s=0.5")
    time.sleep(0.8)  # no more clouds: past the limit
    snap = _tool("snapshot", "--connect", listen, "--layers", "cost")
    assert snap.returncode == 0, snap.stderr
    assert "(stale: cost and lethal read as unknown)" in snap.stdout


def test_snapshot_png_has_a_metre_scale_bar_below_the_map(service, tmp_path):
    _, listen = _mapped_service(service)
    png = tmp_path / "map.png"
    snap = _tool("snapshot", "--connect", listen, "--out", str(png), "--scale", "2")
    assert snap.returncode == 0, snap.stderr
    rows, cols = (int(n) for n in re.search(r"(\d+)x(\d+) cells of", snap.stdout).groups())
    resolution = float(re.search(r"cells of ([\d.]+) m", snap.stdout).group(1))
    image = cv2.imread(str(png))
    key_px = render.legend_strip(cols * 2).shape[0]  # the key takes the rows it needs
    assert image.shape == (22 + rows * 2 + 22 + key_px, cols * 2, 3)  # title, map, scale bar, legend
    bar_m = render.scale_bar_length_m(cols * resolution)
    assert _black_run(image[22 + rows * 2 + 11]) == round(bar_m / resolution * 2)


def test_snapshot_draws_the_cost_layer_alone(service, tmp_path):
    _, listen = _mapped_service(service)
    png = tmp_path / "cost.png"
    snap = _tool("snapshot", "--connect", listen, "--layers", "cost", "--out", str(png))
    assert snap.returncode == 0, snap.stderr
    image = cv2.imread(str(png))
    colours = {tuple(int(v) for v in p) for p in image.reshape(-1, 3)}
    assert {(render.FLAT_GREY,) * 3, render.UNKNOWN_BGR, render.UNKNOWN_ALT_BGR} <= colours


def test_snapshot_draws_any_other_single_layer_as_a_grey_ramp(service, tmp_path):
    _, listen = _mapped_service(service)
    png = tmp_path / "height.png"
    snap = _tool("snapshot", "--connect", listen, "--layers", "height", "--out", str(png), "--scale", "1")
    assert snap.returncode == 0, snap.stderr
    image = cv2.imread(str(png))
    m = image[22:-44]  # between the title and the scale bar and legend
    grey = (m[..., 0] == m[..., 1]) & (m[..., 1] == m[..., 2]) & (m[..., 0] < 255)
    assert len(np.unique(m[grey][:, 0])) > 10  # a ramp of heights along the slope, not one level


def test_snapshot_with_no_service_waits_the_timeout_it_names(service):
    proc, _ = service()
    listen = [a for a in proc.proc.args if a.startswith("tcp/")][0]
    t0 = time.monotonic()
    snap = _tool("snapshot", "--connect", listen, "--ns", "nobody", "--timeout", "2")
    assert snap.returncode == 1
    assert time.monotonic() - t0 >= 2.0
    assert snap.stderr.strip() == ("slopemap snapshot: no reply on nobody/slope_map/latest within 2 s "
                                   "(no queryable on it was reachable)")


def test_health_with_no_service_says_the_timeout_it_waited(service):
    proc, _ = service()
    listen = [a for a in proc.proc.args if a.startswith("tcp/")][0]
    t0 = time.monotonic()
    missing = _tool("health", "--connect", listen, "--ns", "nobody", "--timeout", "1.5")
    assert missing.returncode == 1 and time.monotonic() - t0 >= 1.5
    assert missing.stderr.strip() == "slopemap health: no service alive on nobody/slope_map/alive within 1.5 s"


def test_snapshot_colours_the_map_with_the_services_threshold_not_its_own(service, tmp_path):
    # A 10 deg ramp under a service whose lethal slope is 40 deg: a quarter of the grey ramp. The
    # snapshot's own config (the default, 16.7 deg) would draw it at 0.6 of the ramp.
    _, listen = _mapped_service(service, "--set", "core.lethal.lethal_slope_deg=40")
    png = tmp_path / "map.png"
    snap = _tool("snapshot", "--connect", listen, "--layers", "slope,lethal", "--out", str(png), "--scale", "1")
    assert snap.returncode == 0, snap.stderr
    rows, cols = (int(n) for n in re.search(r"(\d+)x(\d+) cells of", snap.stdout).groups())
    r0, c0 = 22 + rows // 2 - 25, cols // 2 - 25  # on the ramp, clear of the vehicle's marker
    patch = cv2.imread(str(png))[r0 - 3:r0 + 3, c0 - 3:c0 + 3, 0]
    want = render.FLAT_GREY - (render.FLAT_GREY - render.LETHAL_GREY) * 10.0 / 40.0
    assert abs(float(np.median(patch)) - want) < 6, (np.median(patch), want)


def test_latest_and_status_say_the_services_lethal_threshold(service):
    proc, session = service("--set", "core.lethal.lethal_slope_deg=22.5", "--set", "publish.status_period_s=0.2")
    status = svc.Collector()
    status.subscriber = session.declare_subscriber("robot/slope_map/status", status)
    svc.put_scan(session, "robot", svc.ramp_cloud(step_m=0.15))
    replies = svc.wait_for(lambda: [r for r in svc.get_latest(session, "robot/slope_map/latest", "layers=cost") if r.ok],
                           timeout=10)
    assert replies, proc.log_text()
    assert msgpack.unpackb(replies[0].ok.attachment.to_bytes())["lethal_slope_deg"] == 22.5
    st = svc.wait_for(lambda: status.latest_status(), timeout=5)
    assert st and st.lethal_slope_deg == 22.5
