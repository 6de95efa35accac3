"""The service's data path without Zenoh: the latest-only slot, pose intake, frames, rejections, resets."""

from __future__ import annotations

import logging
import math
import threading

import numpy as np
import pytest

from slopemap.config import load
from slopemap import wire
from slopemap.core.mapper import SlopeMapper
from slopemap.core.pose import Pose, yaw_quaternion
from slopemap.pipeline import Counters, LatestSlot, Pipeline, RateLimiter, UpdateTimes

T0 = 1_700_000_000_000_000_000


class RecordingMapper(SlopeMapper):
    """The real core, recording what the pipeline hands to it."""

    def __init__(self, params) -> None:
        super().__init__(params)
        self.calls: list[tuple[np.ndarray, np.ndarray | None, Pose]] = []
        self.sensors: list[tuple[float, float] | None] = []
        self.resets = 0

    def update(self, xyz, roughness, vehicle, sensor_xy_m=None, obstacle_xyz_map=None):
        self.calls.append((np.array(xyz, dtype=np.float64), roughness, vehicle))
        self.sensors.append(sensor_xy_m)
        return super().update(xyz, roughness, vehicle, sensor_xy_m=sensor_xy_m, obstacle_xyz_map=obstacle_xyz_map)

    def reset(self):
        self.resets += 1
        super().reset()


def _pipeline(**flags) -> tuple[Pipeline, RecordingMapper, Counters]:
    cfg = load(environ={}, flags=flags).config
    mapper = RecordingMapper(cfg.core)
    counters = Counters()
    logger = logging.getLogger("slopemap.test")
    return Pipeline(cfg, counters, UpdateTimes(), logger, mapper=mapper), mapper, counters


def _pose(stamp, x=0.0, y=0.0, yaw=0.0):
    return Pose(stamp, (x, y, 0.0), yaw_quaternion(yaw))


def _feed_pose(p: Pipeline, pose: Pose, frame="odom") -> bool:
    return p.on_pose(wire.encode_pose_msgpack(pose, frame), "application/msgpack")


def _cloud(xyz, stamp, frame="odom") -> bytes:
    return wire.encode_cloud_msgpack(np.asarray(xyz, dtype=np.float32), None, stamp, frame)


def test_latest_slot_keeps_the_newest_and_counts_drops():
    slot = LatestSlot()
    assert slot.take(timeout=0.0) is None
    assert slot.put(1) is False
    assert slot.put(2) is True
    assert slot.put(3) is True
    assert slot.take(timeout=0.0) == 3
    assert slot.take(timeout=0.01) is None
    assert (slot.received, slot.dropped) == (3, 2)

    got = []
    t = threading.Thread(target=lambda: got.append(slot.take(timeout=2.0)))
    t.start()
    slot.put("late")
    t.join(2.0)
    assert got == ["late"]


def test_map_frame_cloud_is_used_as_is_with_the_interpolated_pose():
    p, mapper, counters = _pipeline()
    assert _feed_pose(p, _pose(T0, x=0.0))
    assert _feed_pose(p, _pose(T0 + 100_000_000, x=1.0))
    xyz = [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]
    snap = p.process_cloud(_cloud(xyz, T0 + 50_000_000))
    assert snap is not None and snap.seq == 1 and snap.stats.points_in == 2
    pts, rough, vehicle = mapper.calls[0]
    np.testing.assert_allclose(pts, xyz)
    assert rough is None
    assert vehicle.position[0] == pytest.approx(0.5)
    assert counters.get("clouds_processed") == 1
    assert p.latest.snapshot is snap


def test_vehicle_and_sensor_frames_are_transformed():
    p, mapper, _ = _pipeline(**{"input.extrinsics.lidar.translation": [1.0, 0.0, 2.0],
                                "input.extrinsics.lidar.rotation": list(yaw_quaternion(math.pi))})
    _feed_pose(p, _pose(T0, x=10.0, y=5.0, yaw=math.pi / 2))
    p.process_cloud(_cloud([[1.0, 0.0, 0.0]], T0, frame="base_link"))
    np.testing.assert_allclose(mapper.calls[-1][0], [[10.0, 6.0, 0.0]], atol=1e-6)
    # lidar: rotated 180 deg and 1 m ahead, 2 m up on the vehicle
    p.process_cloud(_cloud([[1.0, 0.0, 0.0]], T0, frame="lidar"))
    np.testing.assert_allclose(mapper.calls[-1][0], [[10.0, 5.0, 2.0]], atol=1e-6)


@pytest.mark.parametrize(
    ("payload", "reason"),
    [
        (b"\xff\xfe", "clouds_rejected_unknown_format"),
        (b"", "clouds_rejected_empty"),
    ],
)
def test_undecodable_clouds_are_counted_by_reason(payload, reason):
    p, mapper, counters = _pipeline()
    assert p.process_cloud(payload) is None
    assert counters.get(reason) == 1
    assert p.last_error and not mapper.calls


def test_cloud_without_a_close_pose_or_in_an_unknown_frame_is_rejected():
    p, mapper, counters = _pipeline(**{"input.pose_tolerance_ms": 50})
    assert p.process_cloud(_cloud([[0, 0, 0]], T0)) is None  # no pose at all
    _feed_pose(p, _pose(T0))
    assert p.process_cloud(_cloud([[0, 0, 0]], T0 + 60_000_000)) is None  # 60 ms > 50 ms
    assert counters.get("clouds_rejected_no_pose") == 2
    assert p.process_cloud(_cloud([[0, 0, 0]], T0, frame="map")) is None
    assert counters.get("clouds_rejected_unknown_frame") == 1
    assert not mapper.calls
    assert p.process_cloud(_cloud([[0, 0, 0]], T0 + 40_000_000)) is not None


def test_poses_in_another_frame_or_undecodable_are_rejected():
    p, _, counters = _pipeline()
    assert not _feed_pose(p, _pose(T0), frame="map")
    assert counters.get("poses_rejected_wrong_frame") == 1
    assert not p.on_pose(b"\x00\x01", None)
    assert counters.get("poses_received") == 2
    assert sum(v for k, v in counters.snapshot().items() if k.startswith("poses_rejected_")) == 2


def test_pose_jump_resets_the_map_before_the_next_cloud():
    p, mapper, counters = _pipeline(**{"reset.pose_jump_m": 3.0})
    _feed_pose(p, _pose(T0))
    p.process_cloud(_cloud([[0, 0, 0]], T0))
    _feed_pose(p, _pose(T0 + 100_000_000, x=2.0))  # 2 m: fine
    assert mapper.resets == 0
    _feed_pose(p, _pose(T0 + 200_000_000, x=20.0))  # 18 m: a jump
    assert p.lookup_pose(T0 + 100_000_000) is None or p.lookup_pose(T0 + 100_000_000).position[0] == 20.0
    p.process_cloud(_cloud([[0, 0, 0]], T0 + 200_000_000))
    assert mapper.resets == 1
    assert counters.get("map_resets_pose_jump") == 1
    assert mapper.calls[-1][2].position[0] == 20.0


def test_time_running_backwards_resets_the_map():
    p, mapper, counters = _pipeline(**{"reset.time_backwards_s": 1.0})
    _feed_pose(p, _pose(T0))
    p.process_cloud(_cloud([[0, 0, 0]], T0))
    # a pose 0.5 s old is merely out of order, no reset
    _feed_pose(p, _pose(T0 - 500_000_000))
    p.process_cloud(_cloud([[0, 0, 0]], T0 - 400_000_000))
    assert mapper.resets == 0
    # 30 s back: a restarted replay
    _feed_pose(p, _pose(T0 - 30_000_000_000))
    p.process_cloud(_cloud([[0, 0, 0]], T0 - 30_000_000_000))
    assert mapper.resets == 1
    assert counters.get("map_resets_time_backwards") == 1


def test_cloud_time_backwards_alone_resets_too():
    p, mapper, counters = _pipeline()
    for dt in range(-40, 1):
        _feed_pose(p, _pose(T0 + dt * 1_000_000_000))
    p.process_cloud(_cloud([[0, 0, 0]], T0))
    p.process_cloud(_cloud([[0, 0, 0]], T0 - 20_000_000_000))
    assert counters.get("map_resets_time_backwards") == 1


def test_core_failure_is_counted_not_raised():
    p, mapper, counters = _pipeline()

    def boom(*_a, **_kw):
        raise RuntimeError("bug")

    mapper.update = boom  # type: ignore[method-assign]
    _feed_pose(p, _pose(T0))
    assert p.process_cloud(_cloud([[0, 0, 0]], T0)) is None
    assert counters.get("clouds_rejected_internal_error") == 1
    assert "bug" in p.last_error


def test_rate_limiter_suppresses_and_reports(caplog):
    now = [0.0]
    logger = logging.getLogger("slopemap.test.rl")
    rl = RateLimiter(logger, 5.0, clock=lambda: now[0])
    with caplog.at_level(logging.WARNING, logger="slopemap.test.rl"):
        assert rl.warning("bad", "bad input")
        assert not rl.warning("bad", "bad input")
        assert not rl.warning("bad", "bad input")
        assert rl.warning("other", "other input")
        now[0] = 6.0
        assert rl.warning("bad", "bad input")
    messages = [r.getMessage() for r in caplog.records]
    assert messages == ["bad input", "other input", "bad input (and 2 more like it in the last 5 s)"]


def test_update_times_summary():
    times = UpdateTimes(window=4)
    assert times.summary() == {"last": None, "p50": None, "p95": None, "max": None}
    for ms in (10.0, 1.0, 2.0, 3.0, 4.0):
        times.add(ms)
    s = times.summary()
    assert s["last"] == 4.0 and s["max"] == 10.0 and s["p50"] == 2.5


def test_parse_query_parameters():
    import zenoh

    from slopemap.service.queries import parse_query

    assert parse_query(zenoh.Parameters("")) == (None, "msgpack")
    assert parse_query(zenoh.Parameters("layers=slope,cost;format=cdr")) == (["slope", "cost"], "cdr")
    with pytest.raises(ValueError, match="unknown layer 'x'"):
        parse_query(zenoh.Parameters("layers=slope,x"))
    with pytest.raises(ValueError, match="unknown format 'png'"):
        parse_query(zenoh.Parameters("format=png"))
