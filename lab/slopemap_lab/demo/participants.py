"""The demo's side of its two Zenoh participants: the simulated vehicle's session, connected to the
service (a :class:`slopemap_lab.process.ServiceProcess`), and the Status it watches.

The service listens on ``tcp/127.0.0.1:<free port>`` and the vehicle connects there, both with
multicast scouting off, so the two find each other the same way on any machine with a loopback
(multicast is often blocked on CI hosts and laptops on corporate networks).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from typing import Any

import zenoh

from slopemap import wire
from slopemap.client import ClientError
from slopemap.client.query import latest_reply
from slopemap.client.status import StatusWatch
from slopemap_lab.process import ServiceProcess
from slopemap.service.session import endpoints_config, loopback_endpoint


class DemoError(RuntimeError):
    """The demo cannot go on; ``str()`` is the reason shown to the user."""


def serve_flags(ns: str, port: int, user_sets: Sequence[str], config_file: str | None,
                status_period_s: float) -> list[str]:
    """``slopemap serve`` flags: the demo's zenoh and key settings, then the user's."""
    flags = ["--mode", "peer", "--listen", loopback_endpoint(port), "--ns", ns,
             "--set", "zenoh.overrides.scouting/multicast/enabled=false",
             "--set", f"publish.status_period_s={status_period_s:g}"]
    if config_file:
        flags += ["--config", config_file]
    for item in user_sets:
        flags += ["--set", item]
    return flags


class Vehicle:
    """The simulated vehicle's Zenoh session: publishes clouds and poses, watches Status, queries
    the latest map.

    Args:
        connect: the service's endpoint.
        keys: the service's resolved keys (``cloud``, ``pose``, ``status``, ``latest``, ``alive``).
        cdr: publish ROS 2 CDR (PointCloud2, PoseStamped) instead of msgpack.
    """

    def __init__(self, connect: str, keys: dict[str, str], *, cdr: bool = False) -> None:
        self.keys = keys
        self.cdr = cdr
        self.endpoint = connect
        try:
            self.session = zenoh.open(endpoints_config(connect=[connect]))
        except zenoh.ZError as exc:
            raise DemoError(f"cannot open the vehicle's Zenoh session: {exc}") from None
        enc = zenoh.Encoding(wire.ENCODING_CDR if cdr else wire.ENCODING_MSGPACK)
        block = zenoh.CongestionControl.BLOCK  # a dropped cloud would skew the comparison with the twin
        self.cloud_pub = self.session.declare_publisher(keys["cloud"], encoding=enc, congestion_control=block)
        self.pose_pub = self.session.declare_publisher(keys["pose"], encoding=enc, congestion_control=block)
        self.status = StatusWatch()
        self._status_sub = self.session.declare_subscriber(keys["status"], self.status)
        self._token_seen = threading.Event()
        self._token_lost = threading.Event()
        self._alive_sub = self.session.liveliness().declare_subscriber(keys["alive"], self._on_token,
                                                                       history=True)

    def _on_token(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self._token_seen.set()
        else:
            self._token_lost.set()

    @property
    def token_lost(self) -> bool:
        return self._token_lost.is_set()

    def wait_alive(self, timeout: float, proc: ServiceProcess) -> None:
        """Until the service's liveliness token is seen; DemoError if it exits or times out."""
        deadline = time.monotonic() + timeout
        while not self._token_seen.wait(0.1):
            if proc.poll() is not None:
                raise DemoError(proc.exit_report("the service failed to start"))
            if time.monotonic() > deadline:
                raise DemoError(f"the service did not come up within {timeout:g} s (no liveliness token on "
                                f"{self.keys['alive']}); its log {proc.log_path}:\n{proc.log_tail()}")

    def put_pose(self, pose: Any, frame_id: str) -> None:
        payload = (wire.encode_pose_cdr(pose, frame_id) if self.cdr
                   else wire.encode_pose_msgpack(pose, frame_id))
        self.pose_pub.put(payload)

    def put_cloud(self, payload: bytes) -> None:
        self.cloud_pub.put(payload)

    def encode_cloud(self, xyz: Any, roughness: Any, stamp_ns: int, frame_id: str) -> bytes:
        return (wire.encode_cloud_cdr(xyz, roughness, stamp_ns, frame_id) if self.cdr
                else wire.encode_cloud_msgpack(xyz, roughness, stamp_ns, frame_id))

    def get_latest(self, timeout: float = 10.0) -> tuple[bytes | None, str | None]:
        """``(payload, None)`` of the ``latest`` reply, or ``(None, reason)``."""
        try:
            payload, _ = latest_reply(self.session, self.keys["latest"], timeout_s=timeout)
        except ClientError as exc:
            return None, str(exc)
        return payload, None

    def close(self) -> None:
        try:
            self.session.close()
        except zenoh.ZError:
            pass
