"""Reliability under faults, with real processes on loopback: the service restarts while clients
query, a publisher vanishes mid-stream (the map goes stale, cost unknown), clouds without poses and
poses without clouds, message stamps jumping back and forward, a 10x burst and a flood of clouds.

The router restarting under a client-mode service is tests/integration/test_service_router.py.
Each test prints one ``reliability: {...}`` line with its measured figures (``pytest -s``).

Run as a script (``python test_reliability_faults.py feed <endpoint> <ns>``) this file is the
publisher that the vanishing-publisher test kills; that is why it is one file, a little over 400
lines: the feeder and the tests that kill it share the helpers below.
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import threading
import time

import msgpack
import numpy as np
import pytest
import zenoh

import svc
from slopemap import wire
from slopemap.core import layers
from slopemap_lab.process import ServiceProcess

pytestmark = pytest.mark.serial  # bounds time or rate: run with nothing beside it (Makefile, test)

NS = "robot"
SLOPE_DEG = 10.0
PERIOD_S = 0.1  # 10 Hz clouds
MS = 1_000_000


def report(name: str, **figures) -> None:
    print(f"reliability: {json.dumps({'test': name, **figures}, sort_keys=True)}")


def send_scan(session: zenoh.Session, xyz: np.ndarray, stamp: int, *, ns: str = NS, poses: bool = True,
              cloud: bool = True) -> None:
    """Poses 50 ms either side of ``stamp`` (the vehicle at the origin), then the cloud at ``stamp``.

    The cloud follows its poses by a few ms, as a finished scan follows the localisation: put
    back to back, the large cloud can be delivered first.
    """
    if poses:
        for dt in (-50 * MS, 50 * MS):
            svc.put_pose(session, f"{ns}/pose", svc.pose_at(stamp + dt))
        if cloud:
            time.sleep(0.003)
    if cloud:
        svc.put_cloud(session, f"{ns}/ground_cloud", xyz, stamp)


def stream(session: zenoh.Session, seconds: float, *, stamp0: int | None = None, period_s: float = PERIOD_S,
           xyz: np.ndarray | None = None, **kwargs) -> int:
    """Scans at ``1 / period_s`` Hz for ``seconds``, stamps advancing with the period; the next stamp."""
    xyz = svc.ramp_cloud(slope_deg=SLOPE_DEG, step_m=0.2) if xyz is None else xyz
    stamp = time.time_ns() if stamp0 is None else stamp0
    n = max(1, round(seconds / period_s))
    start = time.monotonic()
    for i in range(n):
        send_scan(session, xyz, stamp, **kwargs)
        stamp += int(period_s * 1e9)
        delay = start + (i + 1) * period_s - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    return stamp


def latest(session: zenoh.Session, parameters: str = "", *, ns: str = NS, timeout: float = 2.0):
    """``(GridMap, attachment dict)`` of one ``latest`` query, or ``(None, error text)``."""
    replies = svc.get_latest(session, f"{ns}/slope_map/latest", parameters, timeout=timeout)
    if not replies:
        return None, "no reply"
    if replies[0].ok is None:
        return None, replies[0].err.payload.to_string()
    ok = replies[0].ok
    att = msgpack.unpackb(ok.attachment.to_bytes()) if ok.attachment is not None else None
    return wire.decode_grid_map_msgpack(ok.payload.to_bytes()), att


def ramp_error_deg(gm) -> float:
    """Largest slope error on the ramp within 12 m of the vehicle (inf if any cell there is unknown)."""
    arrays = wire.grid_map_arrays(gm)
    rows, cols = gm.shape
    yy, xx = np.mgrid[0:rows, 0:cols]
    x = gm.origin.x + (xx + 0.5) * gm.resolution - gm.vehicle.position.x
    y = gm.origin.y + (yy + 0.5) * gm.resolution - gm.vehicle.position.y
    inner = (np.abs(x) < 12) & (np.abs(y) < 12)
    slope = np.degrees(arrays["slope"][inner])
    return float(np.max(np.abs(slope - SLOPE_DEG))) if np.all(np.isfinite(slope)) else math.inf


def status_matching(collector: svc.Collector, predicate, timeout: float = 10.0):
    def check():
        st = collector.latest_status()
        return st if st is not None and predicate(st) else None
    st = svc.wait_for(check, timeout=timeout)
    assert st is not None, f"status never matched; last: {collector.latest_status()}"
    return st


def rejected(counters: dict[str, int], prefix: str = "clouds_rejected_") -> dict[str, int]:
    return {k[len(prefix):]: v for k, v in counters.items() if k.startswith(prefix) and v}


def settled(st) -> bool:
    c = st.counters
    done = c["clouds_processed"] + c["clouds_dropped_overload"] + sum(rejected(c).values())
    return done == c["clouds_received"]


def listen_endpoint(proc: ServiceProcess) -> str:
    args = list(proc.proc.args)
    return args[args.index("--listen") + 1]


# ------------------------------------------------------------------------------------------------


def test_service_restart_while_clients_query(tmp_path):
    """A router, a client that queries ``latest`` every 50 ms and a feeder at 10 Hz; the service
    (client mode) is killed with SIGKILL and started again: the client gets a map within 2 s of the
    new service's liveliness token, and the client never raises."""
    ep = svc.endpoint(svc.free_port())
    router = svc.peer_session(mode="router", listen=[ep])
    client = svc.peer_session(mode="client", connect=[ep])
    feeder = svc.peer_session(mode="client", connect=[ep])
    args = ["--mode", "client", "--connect", ep, "--ns", NS]
    ready: list[float] = []
    gone: list[float] = []

    def on_token(sample: zenoh.Sample) -> None:
        (ready if sample.kind == zenoh.SampleKind.PUT else gone).append(time.monotonic())

    token_sub = client.liveliness().declare_subscriber(f"{NS}/slope_map/alive", on_token, history=True)
    stop = threading.Event()
    answers: list[tuple[float, str, int]] = []  # (time, ok|err|none, seq)
    errors: list[BaseException] = []

    def query_loop() -> None:
        try:
            for _ in range(2000):  # bounded: 2000 x (<= 0.5 s + 50 ms)
                if stop.is_set():
                    return
                gm, info = latest(client, "layers=slope", timeout=0.5)
                t = time.monotonic()
                answers.append((t, "ok", gm.seq) if gm is not None else (t, "none" if info == "no reply" else "err", 0))
                time.sleep(0.05)
        except BaseException as exc:  # noqa: BLE001 - reported by the test
            errors.append(exc)

    def feed_loop() -> None:
        xyz = svc.ramp_cloud(slope_deg=SLOPE_DEG, step_m=0.2)
        for _ in range(600):  # bounded: 60 s at 10 Hz
            if stop.is_set():
                return
            send_scan(feeder, xyz, time.time_ns())
            time.sleep(PERIOD_S)

    procs = [svc.start_service(args, tmp_path / "service-1.log")]
    threads = [threading.Thread(target=query_loop, daemon=True), threading.Thread(target=feed_loop, daemon=True)]
    try:
        assert svc.wait_for(lambda: ready, timeout=15), procs[0].log_text()
        for th in threads:
            th.start()
        assert svc.wait_for(lambda: any(a[1] == "ok" for a in answers), timeout=10), procs[0].log_text()
        time.sleep(0.5)
        procs[0].proc.kill()  # a crash: no undeclaration, no goodbye
        procs[0].proc.wait(5)
        t_kill = time.monotonic()
        assert svc.wait_for(lambda: gone, timeout=10), "the token must go with the process"
        time.sleep(0.5)  # clients query a missing service for a while
        n_ready = len(ready)
        procs.append(svc.start_service(args, tmp_path / "service-2.log"))
        t_start = time.monotonic()
        assert svc.wait_for(lambda: len(ready) > n_ready, timeout=15), procs[1].log_text()
        t_ready = ready[n_ready]
        first = svc.wait_for(lambda: [a for a in answers if a[0] > t_ready and a[1] == "ok"], timeout=10)
        assert first, f"no map after the restart; last answers {answers[-5:]}\n{procs[1].log_text()}"
        gap = first[0][0] - t_ready
        outage = [a for a in answers if t_kill < a[0] < t_ready]
        stop.set()
        for th in threads:
            th.join(5)
        assert not errors, errors
        assert all(a[1] != "ok" for a in outage), "nothing may answer while no service runs"
        assert gap < 2.0, f"first map {gap:.2f} s after ready"
        assert procs[1].proc.poll() is None
        report("service_restart", start_to_ready_s=round(t_ready - t_start, 2),
               ready_to_first_map_s=round(gap, 2), queries_during_outage=len(outage),
               queries_total=len(answers))
        assert procs[1].stop() == 0
    finally:
        stop.set()
        for th in threads:
            if th.is_alive():
                th.join(5)
        token_sub.undeclare()
        for s in (client, feeder, router):
            s.close()
        for p in procs:
            p.close()


def _feeder_main(endpoint: str, ns: str) -> None:
    """The publisher process: 10 Hz scans until killed (bounded at 10 min)."""
    session = svc.peer_session(mode="peer", connect=[endpoint])
    print("feeding", flush=True)
    stream(session, 600.0, ns=ns)


def test_publisher_vanishes_mid_stream_and_the_map_goes_stale(service, tmp_path):
    """A separate publisher process is killed mid-stream: the service stays up, the status shows the
    data ageing, and after ``publish.stale_after_s`` the costmap is republished all unknown and
    ``latest`` returns cost -1 / lethal 255 (attachment ``stale: true``); a new publisher makes the
    map fresh again."""
    stale_after = 1.0
    proc, session = service("--set", f"publish.stale_after_s={stale_after}", "--set", "publish.status_period_s=0.2")
    status, costmaps = svc.Collector(), svc.Collector()
    subs = [session.declare_subscriber(f"{NS}/slope_map/status", status),
            session.declare_subscriber(f"{NS}/slope_map/costmap", costmaps)]
    pub_log = open(tmp_path / "publisher.log", "wb")
    publisher = subprocess.Popen([sys.executable, __file__, "feed", listen_endpoint(proc), NS],
                                 stdout=pub_log, stderr=subprocess.STDOUT, env=svc.service_env())
    try:
        st = status_matching(status, lambda s: s.counters["clouds_processed"] >= 5, timeout=20)
        gm, att = latest(session, "layers=slope,cost,lethal")
        assert gm is not None and att["stale"] is False and att["age_s"] < 0.5, att
        cost = wire.grid_map_arrays(gm)["cost"]
        free_before = int((cost == layers.COST_FREE).sum())
        assert free_before > 1000  # the 10 deg ramp is free ground
        assert ramp_error_deg(gm) < 0.5
        publisher.kill()
        publisher.wait(5)
        t_kill = time.perf_counter()  # the clock of Collector's arrival times
        n_costmaps = len(costmaps.items())

        # the status shows the data ageing while the service stays up
        st = status_matching(status, lambda s: s.cloud_age_s is not None and s.cloud_age_s > stale_after)
        assert proc.proc.poll() is None

        # the costmap is republished once, all unknown
        def stale_costmap():
            return [i for i in costmaps.items()[n_costmaps:]
                    if np.all(np.asarray(wire.cdr.deserialize(i[1], "nav_msgs/msg/OccupancyGrid").data) == -1)]
        got = svc.wait_for(stale_costmap, timeout=5)
        assert got, "no stale costmap after the publisher vanished"
        t_stale = got[0][3]
        gm, att = latest(session, "layers=slope,cost,lethal")
        assert att["stale"] is True and att["age_s"] > stale_after, att
        arrays = wire.grid_map_arrays(gm)
        assert np.all(arrays["cost"] == layers.UNKNOWN_COST) and np.all(arrays["lethal"] == layers.UNKNOWN_U8)
        assert np.isfinite(arrays["slope"]).sum() > 1000  # the slope is kept, for display
        st = status_matching(status, lambda s: s.counters.get("map_stale_events", 0) == 1)
        time.sleep(0.6)
        assert len(stale_costmap()) == 1, "stale republished once, not on every idle turn"

        # a new publisher: fresh again
        stream(session, 0.5)
        gm, att = latest(session, "layers=cost")
        assert att["stale"] is False, att
        assert int((wire.grid_map_arrays(gm)["cost"] == layers.COST_FREE).sum()) > 1000
        report("publisher_vanishes", stale_after_s=stale_after, free_cells_before=free_before,
               stale_costmaps=len(stale_costmap()),
               status_cloud_age_when_stale_s=round(st.cloud_age_s, 2) if st.cloud_age_s else None,
               map_stale_events=st.counters.get("map_stale_events", 0), kill_to_stale_costmap_s=round(t_stale - t_kill, 2))
        assert t_stale - t_kill < stale_after + 1.0
    finally:
        if publisher.poll() is None:
            publisher.kill()
            publisher.wait(5)
        pub_log.close()
        for sub in subs:
            sub.undeclare()
    assert proc.stop() == 0


def test_clouds_without_poses_and_poses_without_clouds(service):
    """Clouds alone are refused (no_pose), counted one by one, and last_error says so; poses alone make
    no map; both make the right map; then poses stop while clouds go on: every cloud is refused and
    the map goes stale although clouds still arrive."""
    proc, session = service("--set", "publish.status_period_s=0.2", "--set", "publish.stale_after_s=1.0")
    status = svc.Collector()
    sub = session.declare_subscriber(f"{NS}/slope_map/status", status)
    time.sleep(0.3)

    stamp = stream(session, 1.0, poses=False)  # clouds, no pose ever
    st = status_matching(status, lambda s: s.counters["clouds_received"] == 10 and settled(s))
    c = st.counters
    assert c.get("clouds_rejected_no_pose", 0) + c["clouds_dropped_overload"] == 10, c
    assert c.get("clouds_rejected_no_pose", 0) >= 8 and c["clouds_processed"] == 0, c
    assert "no pose" in (st.last_error or ""), st.last_error
    assert st.map is None and st.pose_age_s is None
    gm, err = latest(session)
    assert gm is None and "no map yet" in err

    stamp = stream(session, 1.0, stamp0=stamp, cloud=False)  # poses, no cloud
    st = status_matching(status, lambda s: s.counters["poses_received"] == 20)
    assert st.counters["clouds_processed"] == 0 and not rejected(st.counters, "poses_rejected_"), st.counters
    assert st.pose_age_s is not None and st.pose_age_s < 0.5 and st.map is None

    stamp = stream(session, 1.0, stamp0=stamp)  # both
    st = status_matching(status, lambda s: s.counters["clouds_processed"] >= 8 and settled(s))
    gm, att = latest(session, "layers=slope")
    assert att["stale"] is False and ramp_error_deg(gm) < 0.5

    stale_before = st.counters.get("map_stale_events", 0)
    t_stop_poses = time.monotonic()
    stream(session, 2.0, stamp0=stamp + 10_000 * MS, poses=False)  # clouds 10 s past the last pose
    st = status_matching(status, lambda s: s.counters["clouds_received"] == 40 and settled(s))
    c = st.counters
    # Every cloud without a pose is refused, or dropped unseen by the latest-only rule.
    assert c["clouds_rejected_no_pose"] + c["clouds_dropped_overload"] == 30, c
    gm, att = latest(session, "layers=cost")
    assert att["stale"] is True and np.all(wire.grid_map_arrays(gm)["cost"] == layers.UNKNOWN_COST), att
    assert c.get("map_stale_events", 0) == stale_before + 1, c
    report("clouds_without_poses", clouds_refused_no_pose=c["clouds_rejected_no_pose"],
           clouds_processed=c["clouds_processed"], poses_received=c["poses_received"],
           stale_while_clouds_arrive=bool(att["stale"]), age_s_at_check=round(att["age_s"], 2),
           check_after_poses_stopped_s=round(time.monotonic() - t_stop_poses, 2))
    sub.undeclare()
    assert proc.stop() == 0


def test_stamps_jump_forward_and_back(service):
    """Message stamps jump forward by decades, back past ``reset.time_backwards_s`` and back by less:
    only the big backward jump resets the map (once, counted by reason), every cloud is processed,
    the slope stays right, and the map's age (service clock) is never fooled by the stamps."""
    proc, session = service("--set", "publish.status_period_s=0.2")
    status = svc.Collector()
    sub = session.declare_subscriber(f"{NS}/slope_map/status", status)
    time.sleep(0.3)
    t0 = time.time_ns()
    future = (2**31 - 3600) * 1_000_000_000  # an hour before the int32 seconds run out (2038)
    phases = [("normal", t0), ("forward_decades", future), ("back_past_limit", t0 + 60_000 * MS),
              ("back_within_limit", None)]
    figures = {}
    stamp = t0
    sent = 0
    for name, start in phases:
        if start is None:
            start = stamp - 800 * MS  # 0.8 s back, under the 1 s reset limit
        stamp = stream(session, 0.5, stamp0=start)
        sent += 5
        st = status_matching(status, lambda s, n=sent: s.counters["clouds_received"] == n and settled(s))
        gm, att = latest(session, "layers=slope")
        err = ramp_error_deg(gm)
        assert err < 0.5, (name, err)
        assert att["age_s"] < 1.0 and att["stale"] is False, (name, att)
        figures[name] = {"seq": gm.seq, "resets": st.counters["map_resets"], "slope_err_deg": round(err, 3)}
    c = st.counters
    # Every cloud is processed, or dropped unseen by the latest-only rule; none is refused.
    assert c["clouds_processed"] + c["clouds_dropped_overload"] == sent, sorted(c.items())
    assert c["clouds_dropped_overload"] <= 2, sorted(c.items())
    assert c["map_resets"] == 1 and c.get("map_resets_time_backwards") == 1, c
    assert figures["back_past_limit"]["seq"] <= 5  # the map started afresh there
    assert figures["back_within_limit"]["seq"] >= figures["back_past_limit"]["seq"] + 3  # and not here
    report("stamp_jumps", clouds=sent, processed=c["clouds_processed"], map_resets=c["map_resets"], phases=figures)
    sub.undeclare()
    assert proc.stop() == 0


def test_ten_times_burst_of_clouds(service):
    """10 Hz, then 100 Hz for 1 s (10x), then 100 clouds back to back (as fast as the publisher can),
    then 10 Hz: every cloud is processed or counted as dropped for overload, the newest cloud of the
    flood is the one mapped, and 10 Hz afterwards is processed in full again."""
    proc, session = service("--set", "publish.status_period_s=0.2")
    status = svc.Collector()
    sub = session.declare_subscriber(f"{NS}/slope_map/status", status)
    time.sleep(0.3)
    xyz = svc.ramp_cloud(slope_deg=SLOPE_DEG, step_m=0.12)  # ~62k points, 750 kB
    payload_kb = len(wire.encode_cloud_msgpack(xyz, None, 0, "odom")) / 1024
    stamp = stream(session, 1.0, xyz=xyz)
    st0 = status_matching(status, lambda s: s.counters["clouds_received"] == 10 and settled(s))
    stamp = stream(session, 1.0, stamp0=stamp, period_s=PERIOD_S / 10, xyz=xyz)
    st1 = status_matching(status, lambda s: s.counters["clouds_received"] == 110 and settled(s), timeout=20)
    t_flood = time.monotonic()
    for i in range(100):  # poses cover the whole flood first, then the clouds back to back
        svc.put_pose(session, f"{NS}/pose", svc.pose_at(stamp + i * 10 * MS))
    for i in range(100):
        svc.put_cloud(session, f"{NS}/ground_cloud", xyz, stamp + i * 10 * MS)
    flood_send_s = time.monotonic() - t_flood
    last = stamp + 99 * 10 * MS
    st2 = status_matching(status, lambda s: s.counters["clouds_received"] == 210 and settled(s), timeout=20)
    gm, _ = latest(session, "layers=slope")
    assert wire.msgpack_codec.stamp_ns_of(gm.header) == last, "the newest cloud of the flood is mapped"
    stream(session, 1.0, stamp0=last + int(PERIOD_S * 1e9), xyz=xyz)
    st3 = status_matching(status, lambda s: s.counters["clouds_received"] == 220 and settled(s), timeout=20)
    c = [st.counters for st in (st0, st1, st2, st3)]

    def delta(key, i):
        return c[i][key] - c[i - 1][key]
    assert not rejected(c[3]), c[3]
    assert c[3]["clouds_processed"] + c[3]["clouds_dropped_overload"] == 220
    assert c[0]["clouds_dropped_overload"] == 0
    assert delta("clouds_dropped_overload", 3) <= 1, "at 10 Hz after the flood the service keeps up again"
    gm, _ = latest(session, "layers=slope")
    assert ramp_error_deg(gm) < 0.5
    report("burst_10x", cloud_kb=round(payload_kb), burst_100hz_processed=delta("clouds_processed", 1),
           burst_100hz_dropped=delta("clouds_dropped_overload", 1),
           flood_send_s=round(flood_send_s, 2), flood_processed=delta("clouds_processed", 2),
           flood_dropped=delta("clouds_dropped_overload", 2), after_dropped=delta("clouds_dropped_overload", 3),
           update_ms_p50=round(st3.update_ms.p50, 1), update_ms_max=round(st3.update_ms.max, 1),
           rss_mb_before=round(st0.rss_bytes / 2**20, 1), rss_mb_after=round(st3.rss_bytes / 2**20, 1))
    assert st3.rss_bytes - st0.rss_bytes < 100 * 2**20
    sub.undeclare()
    assert proc.stop() == 0


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "feed":
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        _feeder_main(sys.argv[2], sys.argv[3])
    else:
        sys.exit(f"usage: {sys.argv[0]} feed <endpoint> <ns>")
