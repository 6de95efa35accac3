"""Helpers for the integration tests: free ports, loopback sessions, the service as a process."""

from __future__ import annotations

import contextlib
import math
import os
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import zenoh

from slopemap import wire
from slopemap_lab.process import ServiceProcess, child_env
from slopemap.service.session import endpoints_config, free_loopback_port, loopback_endpoint
from slopemap.core.pose import Pose

REPO = Path(__file__).resolve().parents[2]
NO_SCOUTING = '{"scouting/multicast/enabled"=false}'


free_port = free_loopback_port
endpoint = loopback_endpoint


def peer_session(*, mode: str = "peer", connect: list[str] | None = None,
                 listen: list[str] | None = None) -> zenoh.Session:
    """A test session on loopback endpoints only, multicast scouting off."""
    return zenoh.open(endpoints_config(mode=mode, connect=connect or [], listen=listen or []))


def service_env() -> dict[str, str]:
    """The environment of a child process of the tests: no SLOPEMAP_* variables, this checkout first."""
    env = child_env()
    env["PYTHONPATH"] = str(REPO / "service") + os.pathsep + env.get("PYTHONPATH", "")
    return env


def start_service(args: list[str], log_path: Path) -> ServiceProcess:
    """``slopemap serve ARGS`` without multicast scouting, from this checkout, its output in ``log_path``."""
    return ServiceProcess(["--set", f"zenoh.overrides={NO_SCOUTING}", *args], log_path, env=service_env(), cwd=REPO)


def wait_alive(session: zenoh.Session, key: str, timeout: float = 60.0) -> bool:
    """True once a liveliness token on ``key`` is visible from ``session``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        replies = list(session.liveliness().get(key, timeout=1.0))
        if any(r.ok is not None for r in replies):
            return True
        time.sleep(0.1)
    return False


def ramp_cloud(*, slope_deg: float = 10.0, centre: tuple[float, float] = (0.0, 0.0), half_m: float = 15.0,
               step_m: float = 0.1, azimuth_rad: float = 0.0, z0: float = 0.0) -> np.ndarray:
    """Points ``(N, 3)`` of the plane rising at ``slope_deg`` towards ``azimuth_rad`` on a dense grid."""
    xs = np.arange(-half_m, half_m, step_m) + centre[0]
    ys = np.arange(-half_m, half_m, step_m) + centre[1]
    x, y = np.meshgrid(xs, ys)
    along = x * math.cos(azimuth_rad) + y * math.sin(azimuth_rad)
    z = z0 + math.tan(math.radians(slope_deg)) * along
    return np.column_stack([x.ravel(), y.ravel(), z.ravel()]).astype(np.float32)


def ring_scan(height_m: float = 1.8, max_range_m: float = 20.0) -> np.ndarray:
    """A 32-ring scan (1 deg azimuth steps) of flat ground ``height_m`` below the sensor, out to
    ``max_range_m``, float32 ``(N, 3)`` in the sensor frame: a raw cloud of level ground."""
    elev = np.radians(np.linspace(-25.0, -2.0, 32))[:, None]
    az = np.radians(np.arange(0.0, 360.0, 1.0))[None, :]
    d = np.stack(np.broadcast_arrays(np.cos(elev) * np.cos(az), np.cos(elev) * np.sin(az), np.sin(elev)), -1)
    p = d.reshape(-1, 3) * (height_m / -d.reshape(-1, 3)[:, 2])[:, None]
    return p[np.hypot(p[:, 0], p[:, 1]) < max_range_m].astype(np.float32)


def pose_at(stamp_ns: int, x: float = 0.0, y: float = 0.0, z: float = 0.0) -> Pose:
    return Pose(stamp_ns, (x, y, z), (0.0, 0.0, 0.0, 1.0))


def put_pose(session: zenoh.Session, key: str, pose: Pose, frame_id: str = "odom") -> None:
    session.put(key, wire.encode_pose_msgpack(pose, frame_id), encoding="application/msgpack")


def put_cloud(session: zenoh.Session, key: str, xyz: np.ndarray, stamp_ns: int, frame_id: str = "odom",
              roughness: np.ndarray | None = None) -> None:
    # Blocking, as a driver's publisher would: under a burst the default (drop) may lose a cloud in
    # this session's own queue, and the tests count what the service does with every cloud sent.
    session.put(key, wire.encode_cloud_msgpack(xyz, roughness, stamp_ns, frame_id), encoding="application/msgpack",
                congestion_control=zenoh.CongestionControl.BLOCK)


def put_scan(session: zenoh.Session, ns: str, xyz: np.ndarray, *, x: float = 0.0,
             stamp_ns: int | None = None) -> int:
    """Poses 50 ms either side of now (the vehicle at ``(x, 0)``), then, 50 ms later as a driver
    publishes a finished scan, the cloud at that stamp; returns the stamp."""
    t = time.time_ns() if stamp_ns is None else stamp_ns
    for dt in (-50_000_000, 50_000_000):
        put_pose(session, f"{ns}/pose", pose_at(t + dt, x=x))
    time.sleep(0.05)
    put_cloud(session, f"{ns}/ground_cloud", xyz, t)
    return t


def get_latest(session: zenoh.Session, key: str, parameters: str = "", timeout: float = 5.0) -> list[zenoh.Reply]:
    selector = f"{key}?{parameters}" if parameters else key
    return list(session.get(selector, timeout=timeout))


def wait_for(predicate, timeout: float = 10.0, interval: float = 0.05):
    """The first truthy ``predicate()`` within ``timeout`` s, else the last falsy value."""
    deadline = time.monotonic() + timeout
    value = predicate()
    while not value and time.monotonic() < deadline:
        time.sleep(interval)
        value = predicate()
    return value


class Collector:
    """Subscriber callback that keeps every sample (key, payload, encoding, arrival time)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.samples: list[tuple[str, bytes, str, float]] = []

    def __call__(self, sample: zenoh.Sample) -> None:
        item = (str(sample.key_expr), sample.payload.to_bytes(), str(sample.encoding), time.perf_counter())
        with self.lock:
            self.samples.append(item)

    def items(self) -> list[tuple[str, bytes, str, float]]:
        with self.lock:
            return list(self.samples)

    def latest_status(self):
        items = self.items()
        return wire.decode_status_msgpack(items[-1][1]) if items else None


@contextlib.contextmanager
def running_service(args: list[str], log_path: Path) -> Iterator[ServiceProcess]:
    with start_service(args, log_path) as proc:
        yield proc
