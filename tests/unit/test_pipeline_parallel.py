"""Raw clouds segmented in worker processes (``compute.segmentation_workers``) make the very map the
worker thread makes: the same sequence of simulated scans from two raw sources, every layer of every
snapshot compared; and a worker that dies costs its clouds (counted), not the pipeline."""

from __future__ import annotations

import logging
import math
import os
import signal
import time

import numpy as np
import pytest

from slopemap import wire
from slopemap.config import load
from slopemap.core.pose import Pose
from slopemap.pipeline import Counters, Pipeline, UpdateTimes, sources_of
from slopemap.pipeline.inorder import InOrderClouds
from slopemap.pipeline.segworkers import SegmentationWorkers
from slopemap_lab.sim import LidarOptions
from slopemap_lab.sim.drive import Drive
from slopemap_lab.sim.objects import get_object_scene, raw_frames

LIDAR = LidarOptions(rings=32, azimuth_step_deg=1.0)
HEIGHT_M = LIDAR.mount_height_m
#: the rear sensor looks backwards: its points are the front one's turned half a turn about z
YAW_180 = np.array([[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]], np.float32)


def _config(workers: int):
    mount = {"translation": [0.0, 0.0, HEIGHT_M]}
    rear = {"translation": [0.0, 0.0, HEIGHT_M], "rotation": [0.0, 0.0, 1.0, 0.0]}  # x, y, z, w: yaw 180 deg
    flags = {"input.clouds": [{"key": "{ns}/front", "name": "front", "frame": "front", "kind": "raw",
                               "extrinsic": mount},
                              {"key": "{ns}/rear", "name": "rear", "frame": "rear", "kind": "raw",
                               "extrinsic": rear}],
             "core.obstacles.enabled": True, "compute.segmentation_workers": workers}
    return load(environ={}, flags=flags).config


@pytest.fixture(scope="module")
def drive():
    """Two seconds of the street with parked cars: poses, and the scans alternately from front and rear."""
    d = Drive(get_object_scene("street_objects"), speed_mps=3.0, lidar=LIDAR, seed=5)
    frames = list(raw_frames(d, 2.0))
    poses = [wire.encode_pose_msgpack(f.pose, "odom") for f in frames]
    clouds = []
    for k, f in enumerate(frames):
        name = "front" if k % 2 == 0 else "rear"
        xyz = f.xyz_sensor if name == "front" else f.xyz_sensor @ YAW_180  # YAW_180 is its own inverse
        clouds.append((name, wire.encode_cloud_msgpack(np.ascontiguousarray(xyz, np.float32), None, f.stamp_ns,
                                                       name)))
    return poses, clouds


def _pipeline(workers: int):
    cfg = _config(workers)
    counters = Counters()
    p = Pipeline(cfg, counters, UpdateTimes(), logging.getLogger("slopemap.test"), block_for_poses=False)
    return p, counters, {s.name: s for s in sources_of(cfg)}


def _layers_equal(a, b) -> bool:
    if a.keys() != b.keys():
        return False
    return all(np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind == "f") for k in a)


def test_two_raw_sources_segmented_in_workers_make_the_serial_map_to_the_bit(drive):
    poses, clouds = drive
    serial, _, sources = _pipeline(0)
    for pose in poses:
        serial.on_pose(pose, "application/msgpack")
    expected = [serial.process_cloud(payload, "application/msgpack", source=sources[name])
                for name, payload in clouds]
    assert all(s is not None for s in expected)

    parallel, counters, sources = _pipeline(2)
    for pose in poses:
        parallel.on_pose(pose, "application/msgpack")
    workers = SegmentationWorkers(parallel.cfg.input.ground_segmentation, 2, obstacles=True, counters=counters,
                                  logger=logging.getLogger("slopemap.test"))
    workers.start()
    try:
        flow = InOrderClouds(parallel, workers)
        got = []
        for name, payload in clouds:
            if name in flow.busy():  # as the service: a source's next cloud waits for its last one
                while name in flow.busy():
                    got.extend(flow.collect(0.5))
            got.extend(flow.submit(payload, "application/msgpack", received_ns=time.perf_counter_ns(),
                                   source=sources[name]))
        got.extend(flow.drain())
        assert workers.worker_of("front") != workers.worker_of("rear")
    finally:
        workers.close()
    assert len(got) == len(expected)
    for k, (want, have) in enumerate(zip(expected, got)):
        assert have is not None and have.seq == want.seq, k
        assert _layers_equal(want.layers, have.layers), f"snapshot {k} differs"
    by = counters.by_source()
    assert by["front"]["clouds_processed"] + by["rear"]["clouds_processed"] == len(clouds)
    assert by["front"]["points_segmented_other"] > 0


def test_a_killed_worker_costs_its_cloud_counted_and_is_replaced(drive):
    poses, clouds = drive
    p, counters, sources = _pipeline(1)
    for pose in poses:
        p.on_pose(pose, "application/msgpack")
    workers = SegmentationWorkers(p.cfg.input.ground_segmentation, 1, obstacles=True, counters=counters,
                                  logger=logging.getLogger("slopemap.test"))
    workers.start()
    try:
        flow = InOrderClouds(p, workers)
        name, payload = clouds[0]
        assert flow.submit(payload, received_ns=time.perf_counter_ns(), source=sources[name],
                           encoding="application/msgpack") == []
        (old_pid,) = workers.pids
        os.kill(old_pid, signal.SIGKILL)
        assert flow.drain() == [None]  # the cloud it had is refused, with the reason
        assert counters.by_source()[name]["clouds_rejected_segmentation_worker_down"] == 1
        assert counters.snapshot()["segmentation_worker_restarts"] == 1
        name, payload = clouds[1]  # refused while the new worker starts
        assert flow.submit(payload, "application/msgpack", received_ns=time.perf_counter_ns(),
                           source=sources[name]) == [None]
        assert counters.by_source()[name]["clouds_rejected_segmentation_worker_down"] >= 1
        deadline = time.monotonic() + 120.0
        while not workers.ready and time.monotonic() < deadline:
            flow.collect(0.1)
            time.sleep(0.1)
        name, payload = clouds[2]  # mapped once it is ready
        done = flow.submit(payload, "application/msgpack", received_ns=time.perf_counter_ns(), source=sources[name])
        done += flow.drain()
        assert len(done) == 1 and done[0] is not None
        assert workers.pids[0] != old_pid
    finally:
        workers.close()
