"""Fixtures for the integration tests: a service process on a free loopback port and a peer session."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

import svc  # noqa: E402


@pytest.fixture
def service(tmp_path):
    """``(ServiceProcess, Session)``: the service listening on a free port, a test session connected
    to it, and the service alive (token seen). Extra serve flags: ``request.param`` if parametrised."""
    procs = []
    sessions = []

    def start(*extra: str, ns: str = "robot"):
        port = svc.free_port()
        proc = svc.start_service(["--mode", "peer", "--listen", svc.endpoint(port), "--ns", ns, *extra],
                                  tmp_path / f"service-{port}.log")
        procs.append(proc)
        session = svc.peer_session(connect=[svc.endpoint(port)])
        sessions.append(session)
        if not svc.wait_alive(session, f"{ns}/slope_map/alive"):
            raise AssertionError("service not alive:\n" + proc.log_text())
        return proc, session

    yield start
    for session in sessions:
        session.close()
    for proc in procs:
        proc.close()
