"""Publishing one map snapshot: msgpack tiles of every configured layer, the CDR costmap and GridMap
(on the plain keys, and with ``ros2.enabled`` on their ROS 2 topics too, encoded once)."""

from __future__ import annotations

import logging
import time
from typing import TYPE_CHECKING

import zenoh

from slopemap import wire
from slopemap.config import ServiceConfig
from slopemap.core.layers import SPEED_LIMIT
from slopemap.core.snapshot import MapSnapshot
from slopemap.pipeline import Counters
from slopemap.service.encodings import CDR_ENCODING, MSGPACK_ENCODING

if TYPE_CHECKING:
    from slopemap.service.ros2_node import Ros2Node


def speed_mask_enabled(cfg: ServiceConfig) -> bool:
    """The Nav2 speed mask and its filter info go out: asked for, and the speed limit is computed."""
    return cfg.publish.speed_mask and cfg.core.traverse.enabled


def speed_mask_topic(cfg: ServiceConfig) -> str:
    """The ROS 2 topic of the mask, for the filter info: ``publish.speed_mask_topic``, else the key as
    the vehicle's bridge names it (its namespace is ``keys.ns``: key ``robot/slope_map/speed_mask`` is
    topic ``/slope_map/speed_mask``)."""
    if cfg.publish.speed_mask_topic:
        return cfg.publish.speed_mask_topic
    key, ns = cfg.keys.resolved()["speed_mask"], cfg.keys.ns
    return key[len(ns):] if key.startswith(ns + "/") else "/" + key


def ros2_speed_mask_topic(cfg: ServiceConfig) -> str:
    """The mask's topic named in the filter info sent on ROS 2 itself (``ros2.enabled``): its key with a
    leading slash (``/robot/slope_map/speed_mask``), unless ``publish.speed_mask_topic`` says otherwise."""
    return cfg.publish.speed_mask_topic or "/" + cfg.keys.resolved()["speed_mask"]


class MapPublisher:
    """Publishes one snapshot: tiles of every configured layer, then the CDR costmap, the Nav2 speed
    mask (with the traverse layers) and the GridMap."""

    def __init__(self, session: zenoh.Session, cfg: ServiceConfig, counters: Counters, logger: logging.Logger,
                 ros2: Ros2Node | None = None) -> None:
        self.session = session
        self.ros2 = ros2
        self.cfg = cfg
        self.counters = counters
        self.log = logger
        keys = cfg.keys.resolved()
        self.tile_prefix = keys["tile_prefix"]
        pub = cfg.publish
        opts = {"congestion_control": zenoh.CongestionControl.BLOCK, "express": pub.express}
        cdr = {"encoding": CDR_ENCODING, **opts}
        self.costmap = session.declare_publisher(keys["costmap"], **cdr) if pub.costmap else None
        self.grid_map = session.declare_publisher(keys["grid_map"], **cdr) if pub.grid_map else None
        self.speed_mask = (session.declare_publisher(keys["speed_mask"], **cdr)
                           if speed_mask_enabled(cfg) else None)
        self._max_speed_mps = cfg.core.traverse.max_speed()
        self._opts = opts
        self._last_publish: float | None = None

    def due(self) -> bool:
        """True when the rate limit (``min_period_s``) would let a publication through now."""
        return self._last_publish is None or time.monotonic() - self._last_publish >= self.cfg.publish.min_period_s

    def publish(self, snapshot: MapSnapshot) -> bool:
        """Publish unless the last publication was less than ``min_period_s`` ago; True if published."""
        pub = self.cfg.publish
        now = time.monotonic()
        if self._last_publish is not None and now - self._last_publish < pub.min_period_s:
            self.counters.add("publications_skipped_rate_limit")
            return False
        self._last_publish = now
        frame = self.cfg.input.map_frame
        try:
            if pub.tile_layers:
                tiles = wire.encode_tiles_msgpack(snapshot, pub.tile_layers, self.cfg.core.grid.tile_size, frame)
                for suffix, payload in tiles:
                    self.session.put(f"{self.tile_prefix}/{suffix}", payload, encoding=MSGPACK_ENCODING, **self._opts)
            if self.costmap is not None:
                self._put("costmap", self.costmap, wire.encode_occupancy_grid_cdr(snapshot, frame))
            if self.speed_mask is not None and SPEED_LIMIT in snapshot.layers:
                self._put("speed_mask", self.speed_mask, wire.encode_speed_mask_cdr(snapshot, frame, self._max_speed_mps))
            if self.grid_map is not None:
                self._put("grid_map", self.grid_map, wire.encode_grid_map_cdr(snapshot, pub.grid_map_layers, frame))
        except zenoh.ZError as exc:
            self.counters.add("publish_errors")
            self.log.warning("publication of map seq %d failed: %s", snapshot.seq, exc)
            return False
        self.counters.add("publications")
        return True

    def _put(self, name: str, publisher: zenoh.Publisher, payload: bytes) -> None:
        publisher.put(payload)
        if self.ros2 is not None and self.ros2.has(name):
            self.ros2.put(name, payload)
