"""The secure deployment configs refuse the wrong party: a router loaded from
deploy/zenoh/secure/router.json5 (endpoint and certificate paths patched for the test), clients
from deploy/zenoh/secure/slopemap.json5 with each identity's certificate, made at test time
by deploy/certs/make-certs.sh."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import zenoh

import svc
from slopemap import wire
from slopemap.service.session import endpoints_config

DEPLOY = svc.REPO / "deploy"
ROUTER_CONF = DEPLOY / "zenoh" / "secure" / "router.json5"
CLIENT_CONF = DEPLOY / "zenoh" / "secure" / "slopemap.json5"
NS = "robot"  # the namespace the deployed access policy names

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command")


def _make_certs(out: Path, *names: str) -> Path:
    subprocess.run(["bash", str(DEPLOY / "certs" / "make-certs.sh"), "-o", str(out), "-d", "2", *names],
                   check=True, capture_output=True)
    return out


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    return _make_certs(tmp_path_factory.mktemp("pki"), "router", "slopemap", "perception", "operator")


@pytest.fixture(scope="module")
def rogue_pki(tmp_path_factory):
    """Another CA issuing a certificate with the service's name."""
    return _make_certs(tmp_path_factory.mktemp("rogue"), "slopemap")


def _tls_overrides(pki: Path, side: str, name: str | None) -> dict[str, object]:
    items: dict[str, object] = {"transport/link/tls/root_ca_certificate": str(pki / "ca.pem")}
    if name is not None:
        items[f"transport/link/tls/{side}_certificate"] = str(pki / f"{name}.pem")
        items[f"transport/link/tls/{side}_private_key"] = str(pki / f"{name}-key.pem")
    return items


@pytest.fixture(scope="module")
def router(pki):
    """``tls/127.0.0.1:<port>`` of a Python router running the deployed secure router config."""
    port = svc.free_port()
    conf = zenoh.Config.from_file(str(ROUTER_CONF))
    items = {"listen/endpoints": [f"tls/127.0.0.1:{port}"], **_tls_overrides(pki, "listen", "router"),
             **_tls_overrides(pki, "connect", "router")}
    for key, value in items.items():
        conf.insert_json5(key, json.dumps(value))
    session = zenoh.open(conf)
    yield f"tls/127.0.0.1:{port}"
    session.close()


def _client(endpoint: str, pki: Path, name: str | None) -> zenoh.Session:
    """A session from the deployed client config with ``name``'s certificate (None: none)."""
    conf = zenoh.Config.from_file(str(CLIENT_CONF))
    items = {"connect/endpoints": [endpoint], "scouting/timeout": 1500, **_tls_overrides(pki, "connect", name)}
    if name is None:
        for key in ("connect_certificate", "connect_private_key"):
            items[f"transport/link/tls/{key}"] = None
    for key, value in items.items():
        conf.insert_json5(key, json.dumps(value))
    return zenoh.open(conf)


@pytest.fixture
def clients(router, pki):
    opened: list[zenoh.Session] = []

    def open_as(name: str) -> zenoh.Session:
        session = _client(router, pki, name)
        opened.append(session)
        return session

    yield open_as
    for session in opened:
        session.close()


class Watch:
    """Every sample seen on a key expression: (key, payload)."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self.lock = threading.Lock()
        self.seen: list[tuple[str, bytes]] = []
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.seen.append((str(sample.key_expr), sample.payload.to_bytes()))

    def items(self) -> set[tuple[str, bytes]]:
        with self.lock:
            return set(self.seen)


def test_a_client_without_a_certificate_cannot_connect(router, pki):
    with pytest.raises(zenoh.ZError):
        _client(router, pki, None).close()


def test_a_certificate_from_another_ca_cannot_connect(router, pki, rogue_pki):
    conf = zenoh.Config.from_file(str(CLIENT_CONF))
    items = {"connect/endpoints": [router], "scouting/timeout": 1500,
             "transport/link/tls/root_ca_certificate": str(pki / "ca.pem"),  # trusts the real router...
             "transport/link/tls/connect_certificate": str(rogue_pki / "slopemap.pem"),  # ...CN=slopemap, wrong CA
             "transport/link/tls/connect_private_key": str(rogue_pki / "slopemap-key.pem")}
    for key, value in items.items():
        conf.insert_json5(key, json.dumps(value))
    with pytest.raises(zenoh.ZError):
        zenoh.open(conf).close()


def test_plain_tcp_cannot_reach_the_router(router):
    port = int(router.rsplit(":", 1)[1])
    conf = endpoints_config(mode="client", connect=[svc.endpoint(port)])
    conf.insert_json5("scouting/timeout", "1500")
    with pytest.raises(zenoh.ZError):
        zenoh.open(conf).close()


def test_only_the_right_identity_may_publish_each_key(clients):
    watcher = clients("operator")
    watch = Watch(watcher, f"{NS}/**")
    time.sleep(0.3)
    keys = [f"{NS}/slope_map/status", f"{NS}/slope_map/tile/cost/0/0", f"{NS}/ground_cloud", f"{NS}/pose"]
    for name in ("operator", "perception", "slopemap"):
        session = clients(name)
        for key in keys:
            session.put(key, name.encode())
    expected = {(k, b"slopemap") for k in keys[:2]} | {(k, b"perception") for k in keys[2:]}
    svc.wait_for(lambda: watch.items() >= expected, timeout=5.0)
    time.sleep(0.5)  # room for anything that should not arrive
    assert watch.items() == expected


def test_another_identity_cannot_pose_as_the_service(clients):
    """Neither the liveliness token (the healthcheck) nor the latest queryable can be spoofed."""
    asker = clients("operator")
    impostor = clients("perception")
    token = impostor.liveliness().declare_token(f"{NS}/slope_map/alive")
    queryable = impostor.declare_queryable(f"{NS}/slope_map/latest",
                                           lambda q: q.reply(f"{NS}/slope_map/latest", b"forged"))
    time.sleep(0.5)
    try:
        assert not [r for r in asker.liveliness().get(f"{NS}/slope_map/alive", timeout=1.0) if r.ok is not None]
        assert not [r for r in asker.get(f"{NS}/slope_map/latest", timeout=1.0) if r.ok is not None]
        # the same declarations from the service's identity are seen
        service = clients("slopemap")
        service_token = service.liveliness().declare_token(f"{NS}/slope_map/alive")
        assert svc.wait_alive(asker, f"{NS}/slope_map/alive", timeout=5.0)
        service_token.undeclare()
    finally:
        token.undeclare()
        queryable.undeclare()


def test_the_service_runs_behind_the_secure_router(router, pki, clients, tmp_path):
    """``slopemap serve`` with the deployed secure client config: alive, fed by perception,
    its map readable by another identity, and the container healthcheck passes."""
    overrides = {"scouting/multicast/enabled": False, **_tls_overrides(pki, "connect", "slopemap")}
    toml_overrides = "{" + ", ".join(f"{json.dumps(k)} = {json.dumps(v)}" for k, v in overrides.items()) + "}"
    flags = ["--zenoh-config", str(CLIENT_CONF), "--connect", router, "--ns", NS,
             "--set", f"zenoh.overrides={toml_overrides}"]
    proc = svc.start_service(flags, tmp_path / "service.log")
    try:
        viewer = clients("operator")
        assert svc.wait_alive(viewer, f"{NS}/slope_map/alive"), proc.log_text()
        perception = clients("perception")
        xyz = svc.ramp_cloud(step_m=0.2)
        gridmap = None
        deadline = time.monotonic() + 15.0
        while gridmap is None and time.monotonic() < deadline:
            svc.put_scan(perception, NS, xyz)
            time.sleep(0.3)
            replies = [r for r in svc.get_latest(viewer, f"{NS}/slope_map/latest", "layers=slope", timeout=2.0)
                       if r.ok is not None]
            if replies:
                gridmap = wire.decode_grid_map_msgpack(replies[0].ok.payload.to_bytes())
        assert gridmap is not None, proc.log_text()
        assert "slope" in gridmap.layers
        health = subprocess.run([sys.executable, "-m", "slopemap.cli", "health", *flags, "--timeout", "5"],
                                env=svc.service_env(), cwd=str(svc.REPO), capture_output=True, text=True,
                                timeout=60)
        assert health.returncode == 0, health.stderr
        assert proc.stop() == 0
    finally:
        proc.close()
