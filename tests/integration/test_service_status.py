"""Status counters after bad, stale and overloading input; resets; clean SIGTERM; liveliness."""

from __future__ import annotations

import signal
import time

import pytest

import svc

pytestmark = pytest.mark.serial  # bounds time or rate: run with nothing beside it (Makefile, test)

NS = "robot"


def _counters(status_collector, predicate, timeout=10.0):
    def check():
        st = status_collector.latest_status()
        return st if st is not None and predicate(st.counters) else None
    st = svc.wait_for(check, timeout=timeout)
    assert st is not None, f"status never matched; last: {status_collector.latest_status()}"
    return st


def test_counters_for_bad_stale_unknown_frame_and_overload(service):
    proc, session = service("--set", "publish.status_period_s=0.2")
    status = svc.Collector()
    sub = session.declare_subscriber(f"{NS}/slope_map/status", status)
    cloud_key, pose_key = f"{NS}/ground_cloud", f"{NS}/pose"
    xyz = svc.ramp_cloud(step_m=0.2)
    t0 = time.time_ns()

    # spaced out, so that none is dropped for overload
    session.put(cloud_key, b"\x81\xa3abc\x01")  # a msgpack map, not a GroundCloud
    time.sleep(0.1)
    session.put(cloud_key, b"\xff\xfe")  # neither msgpack nor CDR
    session.put(pose_key, b"\x00\x01")  # truncated CDR
    time.sleep(0.1)
    svc.put_cloud(session, cloud_key, xyz, t0)  # no pose at all: stale
    st = _counters(status, lambda c: c.get("clouds_rejected_no_pose", 0) >= 1)
    c = st.counters
    rejected_bad = {k: v for k, v in c.items() if k.startswith("clouds_rejected_") and k != "clouds_rejected_no_pose"}
    assert sum(rejected_bad.values()) == 2, c
    assert sum(v for k, v in c.items() if k.startswith("poses_rejected_")) == 1, c
    assert st.last_error

    svc.put_pose(session, pose_key, svc.pose_at(t0))
    svc.put_pose(session, pose_key, svc.pose_at(t0 + 1_000_000_000))
    time.sleep(0.1)
    svc.put_cloud(session, cloud_key, xyz, t0 + 10_000_000_000)  # 9 s after the newest pose: stale
    time.sleep(0.1)
    svc.put_cloud(session, cloud_key, xyz, t0 + 500_000_000, frame_id="lidar_nowhere")
    st = _counters(status, lambda c: c.get("clouds_rejected_no_pose", 0) >= 2
                   and c.get("clouds_rejected_unknown_frame", 0) >= 1)
    assert st.counters["poses_received"] == 3

    # overload: a burst far faster than the core runs, poses covering every stamp
    for i in range(40):
        svc.put_pose(session, pose_key, svc.pose_at(t0 + 1_000_000_000 + i * 50_000_000))
    big = svc.ramp_cloud(step_m=0.08)  # ~140k points
    for i in range(30):
        svc.put_cloud(session, cloud_key, big, t0 + 1_000_000_000 + i * 50_000_000)

    def settled(c):
        done = c["clouds_processed"] + c["clouds_dropped_overload"] + sum(
            v for k, v in c.items() if k.startswith("clouds_rejected_"))
        return c["clouds_received"] == 35 and done == 35 and c["clouds_processed"] >= 1

    st = _counters(status, settled, timeout=20)
    c = st.counters
    assert c["clouds_dropped_overload"] > 0, c
    assert st.map is not None and st.map.seq == c["clouds_processed"]
    assert st.update_ms.p50 is not None and st.update_ms.max >= st.update_ms.p50
    assert st.uptime_s > 0
    sub.undeclare()
    assert proc.stop() == 0


def test_pose_jump_and_time_backwards_reset_the_map(service):
    proc, session = service("--set", "publish.status_period_s=0.2", "--set", "reset.pose_jump_m=3.0")
    status = svc.Collector()
    sub = session.declare_subscriber(f"{NS}/slope_map/status", status)
    xyz = svc.ramp_cloud(step_m=0.2)
    t0 = time.time_ns()
    # Each cloud follows its poses by a few ms, as a scan follows the localisation: put back to
    # back, the large cloud can be delivered before the small poses.
    for dt in (0, 100_000_000):
        svc.put_pose(session, f"{NS}/pose", svc.pose_at(t0 + dt))
    time.sleep(0.01)
    svc.put_cloud(session, f"{NS}/ground_cloud", xyz, t0 + 50_000_000)
    _counters(status, lambda c: c["clouds_processed"] == 1)
    # the vehicle teleports 10 m
    svc.put_pose(session, f"{NS}/pose", svc.pose_at(t0 + 200_000_000, x=10.0))
    svc.put_pose(session, f"{NS}/pose", svc.pose_at(t0 + 300_000_000, x=10.0))
    time.sleep(0.01)
    svc.put_cloud(session, f"{NS}/ground_cloud", xyz + [10.0, 0, 0], t0 + 250_000_000)
    st = _counters(status, lambda c: c["clouds_processed"] == 2)
    assert st.counters.get("map_resets_pose_jump") == 1
    assert st.map.seq == 1  # the map started afresh
    # time runs backwards by 60 s (a replay restarted)
    back = t0 - 60_000_000_000
    for dt in (0, 100_000_000):
        svc.put_pose(session, f"{NS}/pose", svc.pose_at(back + dt))
    time.sleep(0.01)
    svc.put_cloud(session, f"{NS}/ground_cloud", xyz, back + 50_000_000)
    st = _counters(status, lambda c: c["clouds_processed"] == 3)
    assert st.counters.get("map_resets_time_backwards") == 1
    assert st.counters["map_resets"] == 2
    assert st.map.seq == 1
    sub.undeclare()
    assert "map reset (pose_jump)" in proc.log_text()
    assert proc.stop() == 0


def test_sigterm_exits_cleanly_and_the_token_goes(service):
    proc, session = service()
    events = []
    sub = session.liveliness().declare_subscriber(f"{NS}/slope_map/alive", lambda s: events.append(s.kind),
                                                  history=True)
    assert svc.wait_for(lambda: events, timeout=5)
    t = time.monotonic()
    proc.proc.send_signal(signal.SIGTERM)
    rc = proc.proc.wait(5)
    elapsed = time.monotonic() - t
    assert rc == 0, proc.log_text()
    assert elapsed < 2.0, f"took {elapsed:.2f} s"
    import zenoh
    assert svc.wait_for(lambda: zenoh.SampleKind.DELETE in events, timeout=5)
    assert not list(r for r in session.liveliness().get(f"{NS}/slope_map/alive", timeout=1.0) if r.ok)
    assert "SIGTERM received" in proc.log_text()
    sub.undeclare()


def test_sigint_also_stops(service):
    proc, _session = service()
    proc.proc.send_signal(signal.SIGINT)
    assert proc.proc.wait(5) == 0


def test_compute_threads_bound_the_cores_opencv_uses(service):
    proc, _ = service("--set", "compute.threads=1")
    assert svc.wait_for(lambda: "1 OpenCV threads" in proc.log_text(), timeout=5.0), proc.log_text()
    proc3, _ = service("--set", "compute.threads=3")
    assert svc.wait_for(lambda: "3 OpenCV threads" in proc3.log_text(), timeout=5.0), proc3.log_text()
