"""End-to-end benchmarks of ``slopemap serve`` on loopback, the service in its own process.

- latency: 100k-point clouds at 10 Hz; time from the cloud's ``put`` to the arrival of the last
  tile of that update (tiles carry the cloud's stamp). Baseline, same run: a raw Zenoh round trip
  of the same payload through an echo process (put -> echo -> receive).
- sustained: 130k-point clouds at 20 Hz; drops (counted by the service), backlog (latency in the
  first vs the last third, and what is left unprocessed), resident memory growth after warm-up,
  CPU seconds per cloud.
- start to ready: process start until its liveliness token is seen.
- two raw sources: two 128 x 1024 scans (about 119k returns each) at 10 Hz each, segmented by the
  service, once with the segmentation in the worker thread and once in two worker processes
  (``compute.segmentation_workers``): sent / processed / dropped per source, put -> last tile
  p50 / p99 against the 100 ms period, CPU per cloud (the service and its workers), and resident
  memory of the service and its workers idle, after the run, and with a 1M-point map (1000 x 1000
  cells at 0.1 m, fed 1M-point ground clouds).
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


#: the rear sensor of the two-raw-source case looks backwards: its points are the front one's turned
#: half a turn about z (the matrix is its own inverse)
_YAW_180 = np.array([[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]], np.float32)


def _raw_config(path: Path, mount_height_m: float) -> Path:
    """Two raw sources (front, rear: the same sensor turned round) and a ground source for the memory figure."""
    path.write_text(f"""
[[input.clouds]]
key = "{{ns}}/front"
name = "front"
frame = "front"
kind = "raw"
extrinsic = {{ translation = [0.0, 0.0, {mount_height_m}] }}

[[input.clouds]]
key = "{{ns}}/rear"
name = "rear"
frame = "rear"
kind = "raw"
extrinsic = {{ translation = [0.0, 0.0, {mount_height_m}], rotation = [0.0, 0.0, 1.0, 0.0] }}

[[input.clouds]]
key = "{{ns}}/ground_cloud"
name = "ground"
""")
    return path


def _raw_scans(count: int) -> tuple[list[tuple[float, np.ndarray]], float]:
    """``count`` 128 x 1024 scans of the forest, the vehicle 0.5 m further along x each (``(x_m, xyz)``,
    float32 ``(N, 3)``, m, sensor frame, no-returns at (0, 0, 0) as an Ouster driver sends them),
    and the sensor's mount height, m."""
    from slopemap.core.pose import Pose
    from slopemap_lab.sim.lidar import LidarOptions
    from slopemap_lab.sim.objects import forest
    from slopemap_lab.sim.organized import organized_scan

    lidar = LidarOptions(rings=128, azimuth_step_deg=360.0 / 1024)
    scene = forest()
    scans = []
    for k in range(count):
        cloud = organized_scan(scene, Pose(0, (0.5 * k, 0.0, 0.0)), lidar, np.random.default_rng(k), no_return="zero")
        scans.append((0.5 * k, np.ascontiguousarray(cloud.xyz.reshape(-1, 3), np.float32)))
    return scans, lidar.mount_height_m


def _tree_rss_cpu(ps) -> tuple[int, int, float]:
    """``(service rss, service + its children's rss, service + children CPU s)`` of the process tree."""
    import psutil

    rss, total, cpu = 0, 0, 0.0
    for k, proc in enumerate([ps, *ps.children(recursive=True)]):
        with contextlib.suppress(psutil.Error):
            mem, t = proc.memory_info().rss, proc.cpu_times()
            rss = mem if k == 0 else rss
            total += mem
            cpu += t.user + t.system
    return rss, total, cpu


def _two_raw_run(workers: int, scans: list[tuple[float, np.ndarray, np.ndarray]], mount_height_m: float,
                 duration_s: float, warmup_s: float, rate_hz: float = 10.0) -> Result:
    """One service, ``compute.segmentation_workers = workers``: both raw sources at ``rate_hz`` for ``duration_s``."""
    import psutil
    from slopemap import wire
    from slopemap.core.pose import Pose

    port = free_loopback_port()
    period_s = 1.0 / rate_hz
    with tempfile.TemporaryDirectory(prefix="slopemap-bench-raw-") as tmp:
        cfg = _raw_config(Path(tmp) / "raw.toml", mount_height_m)
        with _service(port, "--config", str(cfg), "--set", f"compute.segmentation_workers={workers}") as proc:
            ps = psutil.Process(proc.pid)
            session = _session(loopback_endpoint(port))
            try:
                if _wait_token(session, f"{NS}/slope_map/alive", timeout=120.0) is None:
                    raise RuntimeError("service did not come up: " + proc.log_tail())
                time.sleep(1.0)
                idle_rss, idle_total, _ = _tree_rss_cpu(ps)
                tiles = _TileClock()
                sub = session.declare_subscriber(f"{NS}/slope_map/tile/**", tiles)
                time.sleep(0.3)
                put_at: dict[str, dict[int, float]] = {"front": {}, "rear": {}}
                t0_ns = time.time_ns()
                start = time.perf_counter()
                warm: tuple[int, int, float, float] | None = None
                i = 0
                while time.perf_counter() - start < duration_s:
                    delay = start + i * period_s - time.perf_counter()
                    if delay > 0:
                        time.sleep(delay)
                    if warm is None and time.perf_counter() - start >= warmup_s:
                        warm = (*_tree_rss_cpu(ps), time.perf_counter())
                    x_m, xyz, rear_xyz = scans[i % len(scans)]
                    stamp = t0_ns + int(i * period_s * 1e9)
                    for dt_ns in (0, int(period_s * 1e9)):  # the pose at the stamp, and the next one
                        session.put(f"{NS}/pose", wire.encode_pose_msgpack(Pose(stamp + dt_ns, (x_m, 0.0, 0.0)),
                                                                           "odom"), encoding="application/msgpack")
                    # Both sensors fire together (the rear stamped 1 us later): the worst case for a serial service.
                    for name, points, dt_ns in (("front", xyz, 0), ("rear", rear_xyz, 1000)):
                        payload = wire.encode_cloud_msgpack(points, None, stamp + dt_ns, name)
                        put_at[name][stamp + dt_ns] = time.perf_counter()
                        session.put(f"{NS}/{name}", payload, encoding="application/msgpack",
                                    congestion_control=zenoh.CongestionControl.BLOCK)
                    i += 1
                end_rss, end_total, end_cpu = _tree_rss_cpu(ps)
                end_s = time.perf_counter()
                time.sleep(1.5)
                sub.undeclare()
                status = _status(session)
            finally:
                session.close()
    last = tiles.last_by_stamp()
    lat = {n: [(last[s] - t) * 1e3 for s, t in sorted(p.items()) if s in last][3:] for n, p in put_at.items()}
    both = lat["front"] + lat["rear"]
    sources = status.sources if status else {}
    c = status.counters if status else {}
    extra: dict[str, float | int | str] = {}
    for name in ("front", "rear"):
        st = sources.get(name)
        got = {} if st is None else st.model_dump()
        extra[f"{name}_sent"] = len(put_at[name])
        extra[f"{name}_processed"] = got.get("processed", -1)
        extra[f"{name}_dropped"] = got.get("dropped", -1)
        extra[f"{name}_rejected"] = sum(got.get("rejected", {}).values()) if got else -1
        if got.get("rejected"):  # which reasons: a refusal in a throughput run is a finding of its own
            extra[f"{name}_rejected_by"] = ",".join(f"{k}:{v}" for k, v in sorted(got["rejected"].items()))
        extra[f"{name}_p99_ms"] = round(_pct(lat[name], 99), 1)
    processed = c.get("clouds_processed", 0)
    warm_cpu = warm[2] if warm else 0.0
    warm_s = warm[3] if warm else start
    clouds_after_warm = max(1.0, processed * (end_s - warm_s) / max(1e-9, end_s - start))
    extra.update({
        "p99_ms": round(_pct(both, 99), 1), "max_ms": round(max(both), 1) if both else -1,
        "update_p50_ms": round(status.update_ms.p50, 1) if status and status.update_ms.p50 else -1,
        "cpu_ms_per_cloud": round((end_cpu - warm_cpu) / clouds_after_warm * 1e3, 1),
        "cpu_util": round((end_cpu - warm_cpu) / max(1e-9, end_s - warm_s), 2),
        "rss_idle_mb": round(idle_rss / 1e6), "rss_idle_with_workers_mb": round(idle_total / 1e6),
        "rss_after_mb": round(end_rss / 1e6), "rss_after_with_workers_mb": round(end_total / 1e6),
    })
    mode = "worker thread" if workers == 0 else f"{workers} worker processes"
    return Result(f"service two raw sources[2 x {len(scans[0][1]) // 1000}k pts, {rate_hz:g} Hz, {duration_s:.0f} s, "
                  f"{mode}]", _pct(both, 50), _pct(both, 95), target=f"0 dropped, p99 < {period_s * 1e3:.0f} ms",
                  extra=extra)


def _million_point_rss(workers: int, mount_height_m: float, clouds: int) -> Result:
    """Resident memory of the two-raw-source service (``workers`` segmentation processes) idle and
    after ``clouds`` 1M-point ground clouds fill a 1000 x 1000 map at 0.1 m."""
    import psutil

    port = free_loopback_port()
    with tempfile.TemporaryDirectory(prefix="slopemap-bench-rss-") as tmp:
        cfg = _raw_config(Path(tmp) / "raw.toml", mount_height_m)
        with _service(port, "--config", str(cfg), "--set", f"compute.segmentation_workers={workers}",
                      "--set", "core.grid.resolution_m=0.1", "--set", "core.grid.size_m=100") as proc:
            ps = psutil.Process(proc.pid)
            session = _session(loopback_endpoint(port))
            try:
                if _wait_token(session, f"{NS}/slope_map/alive", timeout=120.0) is None:
                    raise RuntimeError("service did not come up: " + proc.log_tail())
                time.sleep(1.0)
                idle_rss, idle_total, _ = _tree_rss_cpu(ps)
                driver = _Driver(session, 1_000_000, 2.0, speed_mps=0.5)
                driver.ramp = _Ramp(1_000_000, half_m=50.0)  # the whole 100 m window, a point a cell
                driver.run(count=clouds)
                time.sleep(2.0)
                status = _status(session)
                rss, total, _ = _tree_rss_cpu(ps)
            finally:
                session.close()
    processed = status.counters.get("clouds_processed", 0) if status else -1
    mode = "worker thread" if workers == 0 else f"{workers} worker processes"
    return Result(f"service resident memory[two raw sources, {mode}]", target="reported",
                  extra={"rss_idle_mb": round(idle_rss / 1e6), "rss_idle_with_workers_mb": round(idle_total / 1e6),
                         "rss_1M_map_mb": round(rss / 1e6), "rss_1M_map_with_workers_mb": round(total / 1e6),
                         "clouds_1M": processed})


def _two_raw_sources(quick: bool) -> list[Result]:
    """The two-raw-source case, serial then parallel, in one run (so they see one machine)."""
    scans, mount_height_m = _raw_scans(2 if quick else 4)
    turned = [(x_m, xyz, np.ascontiguousarray(xyz @ _YAW_180)) for x_m, xyz in scans]  # the rear's, once
    duration_s, warmup_s = (8.0, 2.0) if quick else (60.0, 10.0)
    results = [_two_raw_run(workers, turned, mount_height_m, duration_s, warmup_s) for workers in (0, 2)]
    results += [_million_point_rss(workers, mount_height_m, 3 if quick else 5) for workers in (0, 2)]
    return results


#: the cases of the suite, by name (``slopemap bench service --case NAME``)
CASES = {"start": _start_to_ready, "latency": _latency, "sustained": _sustained, "two_raw": _two_raw_sources}


def run(*, quick: bool, cases: list[str] | None = None) -> list[Result]:
    results: list[Result] = []
    for name in cases or list(CASES):
        results.extend(CASES[name](quick))
    return results
