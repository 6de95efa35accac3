"""The service as a Zenoh client behind a router: the router restarts, the service reconnects."""

from __future__ import annotations

import time

import svc
from slopemap import wire

NS = "fleet1"


def _feed_and_get(session, seq_before: int, timeout: float = 15.0) -> int:
    """Send poses and one ramp cloud until the map's seq passes ``seq_before``; the new seq."""
    xyz = svc.ramp_cloud(step_m=0.2)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        svc.put_scan(session, NS, xyz)
        time.sleep(0.2)
        replies = svc.get_latest(session, f"{NS}/slope_map/latest", "layers=slope", timeout=2.0)
        if replies and replies[0].ok is not None:
            seq = wire.decode_grid_map_msgpack(replies[0].ok.payload.to_bytes()).seq
            if seq > seq_before:
                return seq
    raise AssertionError(f"map seq never passed {seq_before}")


def test_client_mode_survives_a_router_restart(tmp_path):
    port = svc.free_port()
    ep = svc.endpoint(port)
    router = svc.peer_session(mode="router", listen=[ep])
    proc = svc.start_service(["--mode", "client", "--connect", ep, "--ns", NS], tmp_path / "service.log")
    client = None
    try:
        client = svc.peer_session(mode="client", connect=[ep])
        assert svc.wait_alive(client, f"{NS}/slope_map/alive"), proc.log_text()
        seq = _feed_and_get(client, 0)
        client.close()
        router.close()
        time.sleep(1.0)
        assert proc.proc.poll() is None, "the service must not exit when its router goes"
        router = svc.peer_session(mode="router", listen=[ep])
        client = svc.peer_session(mode="client", connect=[ep])
        assert svc.wait_alive(client, f"{NS}/slope_map/alive", timeout=20), proc.log_text()
        seq2 = _feed_and_get(client, seq)
        assert seq2 > seq
        assert proc.proc.poll() is None
        assert proc.stop() == 0
    finally:
        if client is not None:
            client.close()
        router.close()
        proc.close()


def test_a_second_service_on_a_taken_namespace_refuses_naming_the_first(service, tmp_path):
    first, session = service(ns="shared")
    listen = [a for a in first.proc.args if a.startswith("tcp/")][0]
    first_zid = str(session.info.peers_zid()[0])
    second = svc.start_service(["--mode", "peer", "--connect", listen, "--ns", "shared"], tmp_path / "second.log")
    try:
        assert second.proc.wait(30) == 1
        lines = [line for line in second.log_text().splitlines() if line.strip()]
        assert len(lines) == 1 and "already runs on this namespace" in lines[0] and first_zid in lines[0], lines
    finally:
        second.close()
    assert svc.wait_alive(session, "shared/slope_map/alive")  # the first one untouched


def test_a_second_service_shares_the_namespace_when_told_to(service, tmp_path):
    first, session = service(ns="shared")
    listen = [a for a in first.proc.args if a.startswith("tcp/")][0]
    second = svc.start_service(["--mode", "peer", "--connect", listen, "--ns", "shared", "--share-namespace"],
                               tmp_path / "second.log")
    try:
        assert svc.wait_for(lambda: "sharing namespace shared with service" in second.log_text(), timeout=30), \
            second.log_text()
        assert second.proc.poll() is None
    finally:
        second.close()
