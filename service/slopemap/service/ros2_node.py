"""The service as a node of an rmw_zenoh graph: its publishers, subscriptions and liveliness tokens.

What goes on the wire is :mod:`slopemap.ros2`'s; this module only declares it on the session, as
rmw_zenoh_cpp does:

- a transient-local publisher is a zenoh-ext AdvancedPublisher with a cache of ``depth`` samples,
  publisher detection (a late-joining AdvancedSubscriber finds it through liveliness and queries
  the cache) and sporadic heartbeats (a reliable subscriber notices a missed last sample);
- a transient-local subscription is an AdvancedSubscriber with history (late publishers detected,
  ``depth`` samples), subscriber detection and heartbeat recovery;
- every sample carries the attachment (sequence number, source timestamp, the publisher's GID);
- the node's token goes out first and its endpoints' tokens after it; on close the tokens go
  before anything else is undeclared, so the graph never lists an endpoint that no longer answers.
"""

from __future__ import annotations

import itertools
import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh
import zenoh.ext

from slopemap.ros2 import attachment
from slopemap.ros2.graph import Endpoint, RELIABLE
from slopemap.ros2.plan import Plan
from slopemap.service.encodings import CDR_ENCODING

#: How often a transient-local publisher says its newest sequence number when it has changed, s.
HEARTBEAT_PERIOD_S = 1.0


class _Publisher:
    def __init__(self, publisher: Any, gid: bytes) -> None:
        self.publisher = publisher
        self.gid = gid
        self.seq = itertools.count(1)
        self.lock = threading.Lock()

    def put(self, payload: bytes) -> None:
        with self.lock:  # the sequence numbers go out in order
            self.publisher.put(payload, attachment=attachment.encode(next(self.seq), time.time_ns(), self.gid))


class Ros2Node:
    """The node of :class:`~slopemap.ros2.plan.Plan` on a session.

    Args:
        session: the service's session.
        plan: the node, its endpoints and their QoS.
        logger: the service's logger.
    """

    def __init__(self, session: zenoh.Session, plan: Plan, logger: logging.Logger) -> None:
        self.session = session
        self.plan = plan
        self.log = logger
        self.zid = str(session.zid())
        self.tokens = plan.tokens(self.zid)
        self._publishers: dict[str, _Publisher] = {}
        self._declared: list[Any] = []
        self._live: list[Any] = []

    def key(self, endpoint: Endpoint) -> str:
        return endpoint.key(self.plan.domain_id)

    def declare_publishers(self, *, express: bool) -> None:
        """A publisher per output (:attr:`Plan.outputs`)."""
        for name, ep in self.plan.outputs.items():
            opts: dict[str, Any] = {"encoding": CDR_ENCODING, "express": express,
                                    "congestion_control": zenoh.CongestionControl.BLOCK}
            if ep.qos.transient_local:
                miss = (zenoh.ext.MissDetectionConfig(sporadic_heartbeat=HEARTBEAT_PERIOD_S)
                        if ep.qos.reliability == RELIABLE else None)
                pub = zenoh.ext.declare_advanced_publisher(
                    self.session, self.key(ep), cache=zenoh.ext.CacheConfig(ep.qos.depth), publisher_detection=True,
                    sample_miss_detection=miss, **opts)
            else:
                pub = self.session.declare_publisher(self.key(ep), **opts)
            self._declared.append(pub)
            self._publishers[name] = _Publisher(pub, attachment.entity_gid(self.tokens[ep]))

    def has(self, name: str) -> bool:
        return name in self._publishers

    def put(self, name: str, payload: bytes) -> None:
        """Publish ``payload`` (CDR) on output ``name``; raises ``zenoh.ZError`` as a put does."""
        self._publishers[name].put(payload)

    def subscribe(self, endpoint: Endpoint, callback: Callable[[zenoh.Sample], None]) -> None:
        """Subscribe ``endpoint``'s data key (a transient-local one gets the publishers' caches too)."""
        if endpoint.qos.transient_local:
            recovery = (zenoh.ext.RecoveryConfig(heartbeat=True) if endpoint.qos.reliability == RELIABLE else None)
            sub = zenoh.ext.declare_advanced_subscriber(
                self.session, self.key(endpoint), callback,
                history=zenoh.ext.HistoryConfig(detect_late_publishers=True, max_samples=endpoint.qos.depth),
                recovery=recovery, subscriber_detection=True)
        else:
            sub = self.session.declare_subscriber(self.key(endpoint), callback)
        self._declared.append(sub)

    def declare_tokens(self) -> None:
        """The node's token, then one per declared endpoint: from now on the graph lists them."""
        liveliness = self.session.liveliness()
        self._live.append(liveliness.declare_token(self.plan.node_token(self.zid)))
        for token in self.tokens.values():
            self._live.append(liveliness.declare_token(token))

    def withdraw(self) -> None:
        """Undeclare the tokens: the endpoints', then the node's."""
        self._undeclare(reversed(self._live))
        self._live.clear()

    def close(self) -> None:
        """Withdraw, then undeclare the publishers and subscribers."""
        self.withdraw()
        self._undeclare(self._declared)
        self._declared.clear()
        self._publishers.clear()

    @staticmethod
    def _undeclare(items: Any) -> None:
        for item in list(items):
            try:
                item.undeclare()
            except zenoh.ZError:
                pass
