"""What the view's tests share: the service, a simulated drive fed to it, and `slopemap view`."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "integration"))

import svc  # noqa: E402
from slopemap.core.pose import Pose  # noqa: E402
from slopemap_lab.sim import LidarOptions, get_scene  # noqa: E402
from slopemap_lab.sim.drive import drive  # noqa: E402

NS = "robot"
#: The service as the view tests run it: the paper's layers live as tiles, a short stale limit.
SERVICE_SETS = ["--set", "publish.tile_layers=slope,lethal,cost,vegetation", "--set", "publish.stale_after_s=3"]
_FRAMES: list | None = None


def sim_frames(n: int = 8):
    """``n`` LiDAR revolutions of the berms scene (a 37 deg berm ring: lethal cells in view), cast
    once per test run (about 0.1 s each) and replayed."""
    global _FRAMES
    if _FRAMES is None:
        lidar = LidarOptions(rings=32, azimuth_step_deg=0.5)
        _FRAMES = list(drive(get_scene("berms"), seconds=n / 10.0, lidar=lidar, speed_mps=3.0))[:n]
    return _FRAMES


class Drive(threading.Thread):
    """The simulated drive's clouds and poses at ``rate_hz``, forth and back (no pose jump), stamped now."""

    def __init__(self, session, frames, *, ns: str = NS, rate_hz: float = 10.0) -> None:
        super().__init__(daemon=True)
        self.session, self.ns, self.period_s = session, ns, 1.0 / rate_hz
        self.order = list(frames) + list(frames[-2:0:-1])
        self.stop_event = threading.Event()
        self.sent = 0

    def run(self) -> None:
        next_s = time.monotonic()
        while not self.stop_event.is_set():
            f = self.order[self.sent % len(self.order)]
            t = time.time_ns()
            for dt in (-50_000_000, 50_000_000):
                svc.put_pose(self.session, f"{self.ns}/pose", Pose(t + dt, f.pose.position, f.pose.orientation))
            svc.put_cloud(self.session, f"{self.ns}/ground_cloud", f.xyz, t, roughness=f.roughness)
            self.sent += 1
            next_s += self.period_s
            self.stop_event.wait(max(0.0, next_s - time.monotonic()))

    def stop(self) -> None:
        self.stop_event.set()
        self.join(5)


def start_service(port: int, log_path: Path, *extra: str):
    proc = svc.start_service(["--mode", "peer", "--listen", svc.endpoint(port), "--ns", NS, *SERVICE_SETS, *extra],
                             log_path)
    return proc


def serve(log_path: Path, *extra: str) -> tuple[int, object, object]:
    """``(port, service process, peer session)``: a service started with the extra serve flags and
    seen alive (its log in the assertion otherwise, with both closed)."""
    port = svc.free_port()
    proc = start_service(port, log_path, *extra)
    session = svc.peer_session(connect=[svc.endpoint(port)])
    if not svc.wait_alive(session, f"{NS}/slope_map/alive"):
        text = proc.log_text()
        close_all(session, proc)
        raise AssertionError(f"the service never came alive:\n{text}")
    return port, proc, session


class ViewProcess:
    """``slopemap view`` connected to the service on ``service_port``, serving on a free port, reading
    the service's configuration (as a deployment shares one file)."""

    def __init__(self, service_port: int, log_path: Path, *extra: str) -> None:
        self.port = svc.free_port()
        self.log_path = log_path
        self._log = open(log_path, "wb")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "slopemap", "view", "--connect", svc.endpoint(service_port), "--port",
             str(self.port), "--set", f"zenoh.overrides={svc.NO_SCOUTING}", *SERVICE_SETS, *extra],
            stdout=self._log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=svc.service_env(), cwd=svc.REPO)
        self.url = f"http://127.0.0.1:{self.port}/"
        if not svc.wait_for(lambda: self.stats() is not None or self.proc.poll() is not None, timeout=20):
            raise AssertionError("view did not start:\n" + self.log_text())
        if self.proc.poll() is not None:
            raise AssertionError("view exited:\n" + self.log_text())

    def stats(self) -> dict | None:
        try:
            with urllib.request.urlopen(self.url + "stats", timeout=2) as resp:
                return json.loads(resp.read())
        except (OSError, urllib.error.URLError, ValueError):
            return None

    def log_text(self) -> str:
        self._log.flush()
        return self.log_path.read_text(errors="replace")

    def close(self) -> int | None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self._log.close()
        return self.proc.returncode


def update_times(status_collector) -> tuple[float | None, float | None]:
    """``(p50, p95)`` of the service's update times in its newest Status, ms."""
    st = status_collector.latest_status()
    return (st.update_ms.p50, st.update_ms.p95) if st is not None else (None, None)


def close_all(*parts) -> None:
    """Stop a test's drive, close its page, view, session and service, in that order; None skipped."""
    for part in parts:
        if part is None:
            continue
        if isinstance(part, Drive):
            part.stop()
        else:
            part.close()
