"""A fleet on one router: two services with their own namespaces, as clients from the deployed
client config (deploy/zenoh/client.json5, endpoint patched), and one `get` on
``*/slope_map/latest`` that gets a map from each vehicle."""

from __future__ import annotations

import subprocess
import sys
import time

import svc
from slopemap import wire

CLIENT_CONF = svc.REPO / "deploy" / "zenoh" / "client.json5"
FLEET = ("truck1", "truck2")


def _feed(session, ns: str, offset_x: float) -> None:
    svc.put_scan(session, ns, svc.ramp_cloud(step_m=0.25, centre=(offset_x, 0.0)), x=offset_x)


def _latest_by_ns(session) -> dict[str, object]:
    out = {}
    for reply in svc.get_latest(session, "*/slope_map/latest", "layers=slope", timeout=3.0):
        if reply.ok is not None:
            out[str(reply.ok.key_expr).split("/", 1)[0]] = wire.decode_grid_map_msgpack(reply.ok.payload.to_bytes())
    return out


def test_one_router_serves_every_vehicle_map(tmp_path):
    ep = svc.endpoint(svc.free_port())
    router = svc.peer_session(mode="router", listen=[ep])
    procs = [svc.start_service(["--zenoh-config", str(CLIENT_CONF), "--connect", ep, "--ns", ns],
                                tmp_path / f"{ns}.log") for ns in FLEET]
    client = None
    try:
        client = svc.peer_session(mode="client", connect=[ep])
        for ns, proc in zip(FLEET, procs):
            assert svc.wait_alive(client, f"{ns}/slope_map/alive"), proc.log_text()
        maps: dict[str, object] = {}
        deadline = time.monotonic() + 20.0
        while set(maps) != set(FLEET) and time.monotonic() < deadline:
            for i, ns in enumerate(FLEET):
                if ns not in maps:
                    _feed(client, ns, offset_x=100.0 * i)
            time.sleep(0.3)
            maps = _latest_by_ns(client)
        assert set(maps) == set(FLEET), "\n".join(p.log_text() for p in procs)
        # one reply per vehicle, each its own map: truck2 drives 100 m east of truck1
        x0 = {ns: m.origin.x for ns, m in maps.items()}
        assert 90.0 < x0["truck2"] - x0["truck1"] < 110.0

        # the container healthcheck finds each vehicle by its namespace, and only an existing one
        def health(ns: str) -> int:
            return subprocess.run([sys.executable, "-m", "slopemap.cli", "health", "--zenoh-config",
                                   str(CLIENT_CONF), "--connect", ep, "--ns", ns, "--timeout", "2"],
                                  env=svc.service_env(), cwd=str(svc.REPO), capture_output=True,
                                  timeout=60).returncode
        assert health("truck2") == 0
        assert health("truck3") == 1
        for proc in procs:
            assert proc.stop() == 0
    finally:
        if client is not None:
            client.close()
        for proc in procs:
            proc.close()
        router.close()
