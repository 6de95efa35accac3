"""Several LiDARs at once: a front and a rear sensor, each on its own key with its own extrinsic,
at 10 Hz each (in phase and half a period apart). Neither starves, the counts add up per source,
the map covers both fields of view as accurately as one sensor maps its own, a source that stops
goes stale alone, and a key expression makes one source per key it matches."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import svc

from slopemap.client.query import latest
from slopemap.core.pose import Pose, compose, transform_points, yaw_quaternion
from slopemap_lab.sim.lidar import to_frame

pytestmark = pytest.mark.serial  # bounds time or rate: run with nothing beside it (Makefile, test)

NS = "robot"
SLOPE_DEG = 10.0
MOUNTS = {"front": Pose(0, (2.0, 0.0, 1.5), (0.0, 0.0, 0.0, 1.0)),
          "rear": Pose(0, (-2.0, 0.0, 1.5), yaw_quaternion(math.pi))}
PERIOD_NS = 100_000_000


def _config(tmp_path, *, stale_after_s: float = 2.0, wildcard: bool = False) -> str:
    lines = [f"[publish]\nstatus_period_s = 0.1\nstale_after_s = {stale_after_s}\n"]
    if wildcard:
        lines.append('[[input.clouds]]\nkey = "{ns}/lidar/*"\n')
        for name, m in MOUNTS.items():
            q = ", ".join(f"{v:.17g}" for v in m.orientation)
            lines.append(f"[input.extrinsics.{name}]\ntranslation = [{', '.join(map(str, m.position))}]\n"
                         f"rotation = [{q}]\n")
    else:
        for name, m in MOUNTS.items():
            q = ", ".join(f"{v:.17g}" for v in m.orientation)
            lines.append(f'[[input.clouds]]\nkey = "{{ns}}/lidar/{name}"\nname = "{name}"\nframe = "{name}"\n'
                         f"extrinsic = {{ translation = [{', '.join(map(str, m.position))}], rotation = [{q}] }}\n")
    path = tmp_path / "sources.toml"
    path.write_text("\n".join(lines))
    return str(path)


def _half_plane(mount: Pose, vehicle: Pose) -> np.ndarray:
    """The 10 deg plane rising towards +x, as the sensor on ``mount`` sees it: the half in front of
    it (sensor x > 0.5 m) within 12 m, in the sensor's frame."""
    xs = np.arange(-16.0, 16.0, 0.12)
    x, y = np.meshgrid(xs, xs)
    xyz = np.column_stack([x.ravel(), y.ravel(), math.tan(math.radians(SLOPE_DEG)) * x.ravel()])
    sensor = compose(vehicle, mount)
    local = to_frame(xyz, sensor)
    keep = (local[:, 0] > 0.5) & (np.hypot(local[:, 0], local[:, 1]) < 12.0)
    noise = np.random.default_rng(len(keep) + int(mount.position[0])).normal(0.0, 0.02, (int(keep.sum()), 3))
    return (local[keep] + noise).astype(np.float32)  # 2 cm of range noise, as a LiDAR's


def _drive(session, t0: int, cycles: int, phase_ns: int, senders=("front", "rear"), topic=lambda n: n) -> dict:
    """Poses for the whole run first (the vehicle stands at the origin), then ``cycles`` clouds per
    sensor at 10 Hz in real time, the rear ``phase_ns`` after the front; returns clouds sent."""
    vehicle = Pose(t0, (0.0, 0.0, 0.0))
    for k in range(0, cycles * 5 + 10):
        svc.put_pose(session, f"{NS}/pose", Pose(t0 + k * 20_000_000, (0.0, 0.0, 0.0)))
    clouds = {name: _half_plane(MOUNTS[name], vehicle) for name in senders}
    sent = dict.fromkeys(senders, 0)
    start = time.monotonic()
    for k in range(cycles):
        for name in senders:
            offset = 0 if name == "front" else phase_ns
            stamp = t0 + k * PERIOD_NS + offset
            while time.monotonic() < start + (k * PERIOD_NS + offset) / 1e9:
                time.sleep(0.002)
            svc.put_cloud(session, f"{NS}/lidar/{topic(name)}", clouds[name], stamp, frame_id=name)
            sent[name] += 1
    return sent


def _sources(status, predicate, timeout=10.0):
    st = svc.wait_for(lambda: (s := status.latest_status()) and s.sources and predicate(s.sources) and s,
                      timeout=timeout)
    assert st, f"status never matched; last: {status.latest_status()}"
    return st.sources


@pytest.mark.parametrize("phase_ms", [0, 50])
def test_two_lidars_neither_starves_and_the_map_covers_both_fields_of_view(service, tmp_path, phase_ms):
    _, session = service("--config", _config(tmp_path))
    status = svc.Collector()
    sub = session.declare_subscriber(f"{NS}/slope_map/status", status)
    sent = _drive(session, time.time_ns(), 30, phase_ms * 1_000_000)
    sources = _sources(status, lambda s: all(s[n].processed + s[n].dropped + sum(s[n].rejected.values())
                                             >= sent[n] for n in sent))
    for name, n in sent.items():
        s = sources[name]
        assert s.received == n == s.processed + s.dropped + sum(s.rejected.values()), (name, s)
        assert s.processed >= 0.95 * n, (name, s)
        assert s.kind == "ground" and s.rate_hz is not None and 5.0 < s.rate_hz < 20.0 and not s.stale
    m = latest(session, f"{NS}/slope_map/latest", layers=["slope"])
    slope = m.layer("slope")
    r = m.resolution_m
    cx = m.origin_m[0] + (np.arange(slope.shape[1]) + 0.5) * r
    cy = m.origin_m[1] + (np.arange(slope.shape[0]) + 0.5) * r
    near = (np.abs(cy) < 6.0)[:, None]
    ahead, behind = near & ((cx > 5.0) & (cx < 12.0))[None, :], near & ((cx < -5.0) & (cx > -12.0))[None, :]
    known = np.isfinite(slope)
    assert known[ahead].mean() > 0.9 and known[behind].mean() > 0.9  # each sensor's half, both mapped
    err = np.degrees(slope[known & (ahead | behind)]) - SLOPE_DEG
    rmse_both = float(np.sqrt(np.mean(err ** 2)))
    # one sensor alone, in-process, on its own clouds: the pair must map no worse
    from slopemap.core.mapper import SlopeMapper

    alone = SlopeMapper()
    vehicle = Pose(0, (0.0, 0.0, 0.0))
    front = compose(vehicle, MOUNTS["front"])
    for _ in range(30):
        snap = alone.update(transform_points(_half_plane(MOUNTS["front"], vehicle), front), None, vehicle,
                            sensor_xy_m=front.position[:2])
    one = snap.layers["slope"]
    err_one = np.degrees(one[np.isfinite(one) & ahead]) - SLOPE_DEG
    rmse_one = float(np.sqrt(np.mean(err_one ** 2)))
    print(f"phase {phase_ms} ms: slope RMSE two sensors {rmse_both:.3f} deg, front alone {rmse_one:.3f} deg")
    assert rmse_both <= rmse_one + 0.05
    sub.undeclare()


def test_a_source_that_stops_goes_stale_alone(service, tmp_path):
    _, session = service("--config", _config(tmp_path, stale_after_s=0.5))
    status = svc.Collector()
    sub = session.declare_subscriber(f"{NS}/slope_map/status", status)
    t0 = time.time_ns()
    _drive(session, t0, 10, 50_000_000)
    before = _sources(status, lambda s: s["rear"].processed >= 9)["front"].processed
    _drive(session, t0 + 10 * PERIOD_NS, 15, 0, senders=("front",))
    sources = _sources(status, lambda s: s["rear"].stale and s["front"].processed >= before + 14)
    assert sources["rear"].stale and not sources["front"].stale
    assert sources["rear"].age_s > 0.5 and sources["front"].age_s < 0.5
    sub.undeclare()


def test_a_key_expression_makes_a_source_of_each_key_it_matches(service, tmp_path):
    _, session = service("--config", _config(tmp_path, wildcard=True))
    status = svc.Collector()
    sub = session.declare_subscriber(f"{NS}/slope_map/status", status)
    sent = _drive(session, time.time_ns(), 8, 50_000_000)
    sources = _sources(status, lambda s: len(s) == 2 and all(v.received >= 8 and v.processed >= 7
                                                             for v in s.values()))
    assert set(sources) == {f"{NS}/lidar/front", f"{NS}/lidar/rear"}
    assert all(s.received == sent[k.rsplit("/", 1)[1]] for k, s in sources.items())
    sub.undeclare()
