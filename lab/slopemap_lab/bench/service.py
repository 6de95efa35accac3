"""End-to-end benchmarks of ``slopemap serve`` on loopback, the service in its own process.

- latency: 100k-point clouds at 10 Hz; time from the cloud's ``put`` to the arrival of the last
  tile of that update (tiles carry the cloud's stamp). Baseline, same run: a raw Zenoh round trip
  of the same payload through an echo process (put -> echo -> receive).
- sustained: 130k-point clouds at 20 Hz; drops (counted by the service), backlog (latency in the
  first vs the last third, and what is left unprocessed), resident memory growth after warm-up,
  CPU seconds per cloud.
- start to ready: process start until its liveliness token is seen.
"""

from __future__ import annotations

import contextlib
import math
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import zenoh

from slopemap_lab.bench.common import Result
from slopemap_lab.process import ServiceProcess, child_env
from slopemap.service.session import endpoints_config, free_loopback_port, loopback_endpoint

NO_SCOUTING = '{"scouting/multicast/enabled"=false}'
NS = "bench"

_ECHO = r"""
import sys, zenoh
from slopemap.service.session import endpoints_config
s = zenoh.open(endpoints_config(listen=[sys.argv[1]]))
pub = s.declare_publisher("bench/echo/out", congestion_control=zenoh.CongestionControl.BLOCK, express=True)
sub = s.declare_subscriber("bench/echo/in", lambda sample: pub.put(sample.payload))
tok = s.liveliness().declare_token("bench/echo/alive")
sys.stdin.read()
s.close()
"""


def _session(connect: str) -> zenoh.Session:
    return zenoh.open(endpoints_config(connect=[connect]))


def _wait_token(session, key: str, timeout: float = 20.0) -> float | None:
    """perf_counter time when a token on ``key`` was first seen, None on timeout."""
    seen = threading.Event()
    stamp: list[float] = []

    def on_token(sample) -> None:
        if not stamp:
            stamp.append(time.perf_counter())
            seen.set()

    sub = session.liveliness().declare_subscriber(key, on_token, history=True)
    try:
        seen.wait(timeout)
    finally:
        sub.undeclare()
    return stamp[0] if stamp else None


@contextlib.contextmanager
def _service(port: int, *extra: str) -> Iterator[ServiceProcess]:
    with tempfile.TemporaryDirectory(prefix="slopemap-bench-") as tmp:
        proc = ServiceProcess(["--mode", "peer", "--listen", loopback_endpoint(port), "--ns", NS,
                               "--set", f"zenoh.overrides={NO_SCOUTING}", "--set", "log.level=WARNING", *extra],
                              Path(tmp) / "service.log")
        try:
            yield proc
        finally:
            proc.stop()


class _Ramp:
    """Ramp clouds of about ``n_points`` points on a square grid, re-centred on the moving vehicle."""

    def __init__(self, n_points: int, half_m: float = 15.0, slope_deg: float = 10.0) -> None:
        side = int(math.ceil(math.sqrt(n_points)))
        g = np.linspace(-half_m, half_m, side, dtype=np.float32)
        x, y = np.meshgrid(g, g)
        self.rel = np.column_stack([x.ravel(), y.ravel()])[:n_points]
        self.k = math.tan(math.radians(slope_deg))

    def cloud(self, vehicle_x: float) -> np.ndarray:
        xy = self.rel + np.array([vehicle_x, 0.0], dtype=np.float32)
        z = (self.k * xy[:, 0]).astype(np.float32)
        return np.column_stack([xy, z])


class _Driver:
    """Puts poses and clouds like a vehicle at ``speed_mps`` along +x; records put times by stamp."""

    def __init__(self, session, n_points: int, rate_hz: float, speed_mps: float = 2.0) -> None:
        from slopemap import wire
        from slopemap.core.pose import Pose

        self.wire, self.Pose = wire, Pose
        self.session = session
        self.ramp = _Ramp(n_points)
        self.period = 1.0 / rate_hz
        self.speed = speed_mps
        self.put_at: dict[int, float] = {}
        self.payload_bytes = 0
        self.t0_ns = time.time_ns()

    def _pose(self, stamp_ns: int):
        x = self.speed * (stamp_ns - self.t0_ns) / 1e9
        return self.Pose(stamp_ns, (x, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)), x

    def run(self, duration_s: float | None = None, count: int | None = None) -> None:
        wire = self.wire
        start = time.perf_counter()
        i = 0
        while True:
            if count is not None and i >= count:
                break
            if duration_s is not None and time.perf_counter() - start >= duration_s:
                break
            due = start + i * self.period
            delay = due - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            stamp = self.t0_ns + int(i * self.period * 1e9) + 1
            pose, x = self._pose(stamp)
            ahead, _ = self._pose(stamp + int(self.period * 1e9))
            self.session.put(f"{NS}/pose", wire.encode_pose_msgpack(pose, "odom"), encoding="application/msgpack")
            self.session.put(f"{NS}/pose", wire.encode_pose_msgpack(ahead, "odom"), encoding="application/msgpack")
            payload = wire.encode_cloud_msgpack(self.ramp.cloud(x), None, stamp, "odom")
            self.payload_bytes = len(payload)
            self.put_at[stamp] = time.perf_counter()
            self.session.put(f"{NS}/ground_cloud", payload, encoding="application/msgpack")
            i += 1


class _TileClock:
    """Arrival time of the last tile of each update, by the update's stamp.

    The arrival time is taken first; the stamp is read from the tile after (a few microseconds),
    so that only the stamps, not the payloads, are kept.
    """

    def __init__(self) -> None:
        import msgpack

        self._unpackb = msgpack.unpackb
        self.lock = threading.Lock()
        self.last: dict[int, float] = {}

    def __call__(self, sample) -> None:
        t = time.perf_counter()
        stamp = self._unpackb(sample.payload.to_bytes(), raw=False)["header"]["stamp"]
        key = stamp["sec"] * 1_000_000_000 + stamp["nanosec"]
        with self.lock:
            self.last[key] = max(self.last.get(key, t), t)

    def last_by_stamp(self) -> dict[int, float]:
        with self.lock:
            return dict(self.last)


def _latencies(driver: _Driver, tiles: _TileClock) -> list[float]:
    last = tiles.last_by_stamp()
    return [(last[s] - t) * 1e3 for s, t in sorted(driver.put_at.items()) if s in last]


def _pct(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q)) if values else float("nan")


def _status(session, timeout: float = 3.0):
    from slopemap import wire

    got: list[bytes] = []
    ev = threading.Event()

    def on_status(sample) -> None:
        got.append(sample.payload.to_bytes())
        ev.set()

    sub = session.declare_subscriber(f"{NS}/slope_map/status", on_status)
    ev.wait(timeout)
    sub.undeclare()
    return wire.decode_status_msgpack(got[-1]) if got else None


def _baseline_round_trip(payload_bytes: int, repeats: int) -> Result:
    port = free_loopback_port()
    ep = loopback_endpoint(port)
    echo = subprocess.Popen([sys.executable, "-c", _ECHO, ep], stdin=subprocess.PIPE, env=child_env())
    try:
        session = _session(ep)
        try:
            if _wait_token(session, "bench/echo/alive") is None:
                raise RuntimeError("echo process did not come up")
            payload = os.urandom(payload_bytes)
            got = threading.Event()
            session_sub = session.declare_subscriber("bench/echo/out", lambda _s: got.set())
            samples = []
            for i in range(repeats + 3):
                got.clear()
                t0 = time.perf_counter()
                session.put("bench/echo/in", payload)
                if not got.wait(5.0):
                    continue
                if i >= 3:
                    samples.append((time.perf_counter() - t0) * 1e3)
                time.sleep(0.02)
            session_sub.undeclare()
        finally:
            session.close()
    finally:
        with contextlib.suppress(Exception):
            echo.stdin.close()  # type: ignore[union-attr]
        echo.wait(5)
    return Result(f"baseline zenoh round trip[{payload_bytes / 1e6:.1f} MB, 2 processes]",
                  statistics.median(samples), _pct(samples, 95), target="reference",
                  extra={"p99_ms": round(_pct(samples, 99), 3), "n": len(samples)})


def _latency(quick: bool) -> list[Result]:
    port = free_loopback_port()
    n_clouds = 30 if quick else 300  # a p99 needs a few hundred samples to be more than the maximum
    results: list[Result] = []
    with _service(port) as proc:
        session = _session(loopback_endpoint(port))
        try:
            if _wait_token(session, f"{NS}/slope_map/alive") is None:
                raise RuntimeError("service did not come up: " + proc.log_tail())
            tiles = _TileClock()
            sub = session.declare_subscriber(f"{NS}/slope_map/tile/**", tiles)
            time.sleep(0.3)
            driver = _Driver(session, 100_000, 10.0)
            driver.run(count=n_clouds)
            time.sleep(1.0)
            sub.undeclare()
            lat = _latencies(driver, tiles)[3:]  # the first updates warm caches up
            status = _status(session)
        finally:
            session.close()
    baseline = _baseline_round_trip(driver.payload_bytes, 30 if quick else 60)
    results.append(baseline)
    p50, p95, p99 = _pct(lat, 50), _pct(lat, 95), _pct(lat, 99)
    counters = status.counters if status else {}
    results.append(Result(
        "service cloud put -> last tile[100k pts, 10 Hz]", p50, p95, baseline.name,
        p50 / baseline.median_ms if baseline.median_ms else None,
        target="p50 <= 8 ms, p99 <= 20 ms",
        extra={"p99_ms": round(p99, 3), "n": len(lat), "clouds": n_clouds,
               "dropped": counters.get("clouds_dropped_overload", -1),
               "core_update_p50_ms": round(status.update_ms.p50, 3) if status and status.update_ms.p50 else -1,
               "p99_ratio": round(p99 / baseline.extra["p99_ms"], 2) if baseline.extra["p99_ms"] else -1}))
    return results


def _sustained(quick: bool) -> list[Result]:
    import psutil

    port = free_loopback_port()
    duration = 10.0 if quick else 60.0
    warmup = 3.0 if quick else 10.0
    with _service(port) as proc:
        ps = psutil.Process(proc.pid)
        session = _session(loopback_endpoint(port))
        try:
            if _wait_token(session, f"{NS}/slope_map/alive") is None:
                raise RuntimeError("service did not come up")
            tiles = _TileClock()
            sub = session.declare_subscriber(f"{NS}/slope_map/tile/**", tiles)
            time.sleep(0.3)
            driver = _Driver(session, 130_000, 20.0)
            marks: dict[str, tuple[float, float, int]] = {}

            def sample_at(name: str, when: float) -> None:
                time.sleep(max(0.0, when))
                cpu = ps.cpu_times()
                marks[name] = (cpu.user + cpu.system, time.perf_counter(), ps.memory_info().rss)

            sampler = threading.Thread(target=sample_at, args=("warm", warmup), daemon=True)
            sampler.start()
            driver.run(duration_s=duration)
            sampler.join()
            cpu_end = ps.cpu_times()
            marks["end"] = (cpu_end.user + cpu_end.system, time.perf_counter(), ps.memory_info().rss)
            time.sleep(1.0)
            sub.undeclare()
            status = _status(session)
            rss_settled = ps.memory_info().rss
        finally:
            session.close()
    lat = _latencies(driver, tiles)
    third = max(1, len(lat) // 3)
    first, last = lat[:third], lat[-third:]
    c = status.counters if status else {}
    received = c.get("clouds_received", 0)
    processed = c.get("clouds_processed", 0)
    dropped = c.get("clouds_dropped_overload", 0)
    rejected = sum(v for k, v in c.items() if k.startswith("clouds_rejected_"))
    cpu_s = marks["end"][0] - marks["warm"][0]
    wall_s = marks["end"][1] - marks["warm"][1]
    published = tiles.last_by_stamp()
    processed_rate = len([s for s in driver.put_at if s in published]) / max(1e-9, duration)
    clouds_after_warm = max(1.0, processed * (wall_s / duration))
    growth_mb = (marks["end"][2] - marks["warm"][2]) / 1e6
    return [Result(
        f"service sustained[130k pts, 20 Hz, {duration:.0f} s]", _pct(lat, 50), _pct(lat, 95),
        target="no growing backlog; rss growth <= 10 MB",
        extra={
            "sent": len(driver.put_at), "received": received, "processed": processed, "dropped": dropped,
            "rejected": rejected, "unaccounted": received - processed - dropped - rejected,
            "published_hz": round(processed_rate, 2),
            "lat_p50_first_third_ms": round(_pct(first, 50), 2), "lat_p50_last_third_ms": round(_pct(last, 50), 2),
            "rss_warm_mb": round(marks["warm"][2] / 1e6, 1), "rss_growth_mb": round(growth_mb, 2),
            "rss_after_mb": round(rss_settled / 1e6, 1),
            "cpu_s_per_cloud": round(cpu_s / clouds_after_warm, 4), "cpu_util": round(cpu_s / wall_s, 2),
        })]


def _start_to_ready(quick: bool) -> list[Result]:
    """Process start until the token is seen by a session that was already listening: the service
    connects to it at once, so the figure is not quantised by a connect-retry period."""
    samples = []
    for _ in range(2 if quick else 5):
        port = free_loopback_port()
        watcher = zenoh.open(endpoints_config(listen=[loopback_endpoint(port)]))
        try:
            seen = threading.Event()
            stamp: list[float] = []

            def on_token(_sample, stamp=stamp, seen=seen) -> None:
                stamp.append(time.perf_counter())
                seen.set()

            sub = watcher.liveliness().declare_subscriber(f"{NS}/slope_map/alive", on_token)
            t0 = time.perf_counter()
            with _service(free_loopback_port(), "--connect", loopback_endpoint(port)):
                if seen.wait(20):
                    samples.append((stamp[0] - t0) * 1e3)
            sub.undeclare()
        finally:
            watcher.close()
    return [Result("service start -> ready (token seen)", statistics.median(samples) if samples else None,
                   max(samples) if samples else None, target="<= 2000 ms", extra={"n": len(samples)})]


def run(*, quick: bool) -> list[Result]:
    results: list[Result] = []
    results.extend(_start_to_ready(quick))
    results.extend(_latency(quick))
    results.extend(_sustained(quick))
    return results
