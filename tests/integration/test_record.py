"""`slopemap record` over real Zenoh sessions on loopback, then `slopemap replay` of what it wrote."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import svc
from slopemap import wire
from slopemap.bag import ODOMETRY, POINTCLOUD2, POSE_STAMPED, messages, open_bag
from slopemap.wire.cdr import OCCUPANCY_GRID
from slopemap.config import ServiceConfig, load
from slopemap.core.mapper import SlopeMapper
from slopemap.core.pose import transform_points
from slopemap.recording.record import Recorder
from slopemap.recording.replay import replay_offline
from slopemap.recording.opened import open_for_replay
from slopemap_lab.sim import LidarOptions, get_scene
from slopemap_lab.sim.drive import drive
from slopemap_lab.sim.lidar import to_frame

NS = "robot"


def _end(proc, session) -> None:
    """Kill the recorder if it is still running, and close the publishing session."""
    if proc.poll() is None:
        proc.kill()
        proc.wait()
    session.close()


@pytest.fixture(scope="module")
def frames():
    lidar = LidarOptions(rings=12, azimuth_step_deg=3.0)
    return list(drive(get_scene("slopes"), seconds=0.7, lidar=lidar, seed=11))


def _wait_matching(publishers, timeout=5.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if all(p.matching_status.matching for p in publishers):
            return True
        time.sleep(0.02)
    return False


def _record_msgpack(cfg: ServiceConfig, bag_path, frames, cloud_of) -> Recorder:
    """Record ``frames`` as a robot would send them (msgpack poses, and the clouds ``cloud_of(frame)``
    encodes) with a :class:`Recorder` on ``cfg``; the stopped recorder."""
    port = svc.free_port()
    pub_session = svc.peer_session(listen=[svc.endpoint(port)])
    rec_session = svc.peer_session(connect=[svc.endpoint(port)])
    recorder = Recorder(rec_session, cfg, bag_path, "mcap")
    try:
        recorder.start()
        cloud_pub = pub_session.declare_publisher(f"{NS}/ground_cloud")
        pose_pub = pub_session.declare_publisher(f"{NS}/pose")
        assert _wait_matching([cloud_pub, pose_pub])
        for f in frames:
            pose_pub.put(wire.encode_pose_msgpack(f.pose, "odom"), encoding="application/msgpack")
            cloud_pub.put(cloud_of(f), encoding="application/msgpack")
            time.sleep(0.01)
        assert svc.wait_for(lambda: recorder.written["cloud"] + recorder._queue.qsize() >= len(frames), 3.0)
        time.sleep(0.2)
    finally:
        recorder.stop()
        rec_session.close()
        pub_session.close()
    return recorder


def test_record_then_replay_round_trip(tmp_path, frames):
    """msgpack clouds (vehicle frame) and msgpack poses recorded as CDR; the replayed map equals the
    core fed the same clouds and poses."""
    bag_path = tmp_path / "rec"
    recorder = _record_msgpack(ServiceConfig(), bag_path, frames, lambda f: (
        wire.encode_cloud_msgpack(to_frame(f.xyz, f.pose).astype(np.float32), f.roughness, f.stamp_ns, "base_link")))
    assert recorder.written == {"cloud": len(frames), "pose": len(frames)}
    assert recorder.bag.types == {"/robot/ground_cloud": POINTCLOUD2, "/robot/pose": POSE_STAMPED}

    with open_for_replay(bag_path, ServiceConfig()) as source:
        assert source.selection.cloud_topic == "/robot/ground_cloud"
        assert source.selection.pose_topic == "/robot/pose"
        result = replay_offline(source)
    assert result.metrics["clouds"]["processed"] == len(frames)
    mapper = SlopeMapper(ServiceConfig().core)
    for f in frames:
        xyz = to_frame(f.xyz, f.pose).astype(np.float32)
        want = mapper.update(transform_points(xyz, f.pose), f.roughness, f.pose)
    got = result.snapshot
    assert got.seq == want.seq
    for name, array in want.layers.items():
        assert np.array_equal(got.layers[name], array, equal_nan=array.dtype.kind == "f"), name


def test_cdr_kept_as_is_and_odometry_type_kept(tmp_path, frames):
    """CDR samples are written byte for byte; a pose topic keeps the type of its first sample and a
    later msgpack pose is converted to it; undecodable samples are skipped and counted."""
    port = svc.free_port()
    pub_session = svc.peer_session(listen=[svc.endpoint(port)])
    rec_session = svc.peer_session(connect=[svc.endpoint(port)])
    bag_path = tmp_path / "rec"
    cfg = load(flags={"keys.ns": "car7"}).config
    recorder = Recorder(rec_session, cfg, bag_path, "sqlite3", outputs=True)
    f0, f1 = frames[0], frames[1]
    cloud = wire.encode_cloud_cdr(f0.xyz, f0.roughness, f0.stamp_ns, "odom")
    odom = wire.encode_odometry_cdr(f0.pose, "odom", "base_link")
    try:
        recorder.start()
        pubs = [pub_session.declare_publisher(f"car7/{k}") for k in ("ground_cloud", "pose", "slope_map/costmap")]
        assert _wait_matching(pubs)
        pubs[1].put(odom)
        time.sleep(0.05)
        pubs[1].put(wire.encode_pose_msgpack(f1.pose, "odom"), encoding="application/msgpack")
        pubs[0].put(cloud)
        pubs[0].put(b"\x00\x01\x00\x00garbage")
        snap = SlopeMapper(cfg.core).update(f0.xyz, f0.roughness, f0.pose)
        costmap = wire.encode_occupancy_grid_cdr(snap, "odom")
        pubs[2].put(costmap)
        assert svc.wait_for(lambda: sum(recorder.written.values()) + sum(recorder.skipped.values()) >= 5, 3.0)
    finally:
        recorder.stop()
        rec_session.close()
        pub_session.close()
    assert recorder.written == {"cloud": 1, "pose": 2, "costmap": 1, "grid_map": 0}
    assert recorder.skipped == {"cloud": 1}
    reader = open_bag(bag_path)
    try:
        got = {}
        for conn, _, raw in messages(reader, reader.connections):
            got.setdefault(conn.topic, []).append((conn.msgtype, raw))
    finally:
        reader.close()
    assert got["/car7/ground_cloud"] == [(POINTCLOUD2, cloud)]
    assert got["/car7/slope_map/costmap"] == [(OCCUPANCY_GRID, costmap)]
    (t0, raw0), (t1, raw1) = got["/car7/pose"]
    assert t0 == t1 == ODOMETRY and raw0 == odom
    frame_id, pose = wire.decode_pose(raw1, ros_type="Odometry")
    assert frame_id == "odom" and pose == f1.pose


def test_record_command_stops_on_sigint_and_replays(tmp_path, frames):
    port = svc.free_port()
    pub_session = svc.peer_session(listen=[svc.endpoint(port)])
    out = tmp_path / "drive"
    cmd = [sys.executable, "-m", "slopemap.cli", "record", str(out), "--storage", "sqlite3", "--mode", "peer",
           "--connect", svc.endpoint(port), "--set", f"zenoh.overrides={svc.NO_SCOUTING}"]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, env=svc.service_env(), cwd=str(svc.REPO))
    try:
        cloud_pub = pub_session.declare_publisher(f"{NS}/ground_cloud")
        pose_pub = pub_session.declare_publisher(f"{NS}/pose")
        assert _wait_matching([cloud_pub, pose_pub], timeout=10.0)
        for f in frames:
            pose_pub.put(wire.encode_odometry_cdr(f.pose, "odom"))
            cloud_pub.put(wire.encode_cloud_cdr(f.xyz, f.roughness, f.stamp_ns, "odom"))
            time.sleep(0.01)
        time.sleep(0.3)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=10)
    finally:
        _end(proc, pub_session)
    assert proc.returncode == 0, err
    assert f"/robot/ground_cloud {len(frames)}, /robot/pose {len(frames)}" in err
    with open_for_replay(out, ServiceConfig()) as source:
        assert source.cfg.input.pose_type == "Odometry"
        result = replay_offline(source)
    assert result.metrics["clouds"]["processed"] == len(frames)


def test_record_refuses_an_existing_bag(tmp_path, capsys):
    from slopemap import cli

    (tmp_path / "old").mkdir()
    code = cli.main(["record", str(tmp_path / "old"), "--duration", "1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "exists already" in err[0]


def _record(out, port, *extra):
    cmd = [sys.executable, "-m", "slopemap.cli", "record", str(out), "--mode", "peer", "--connect",
           svc.endpoint(port), "--set", f"zenoh.overrides={svc.NO_SCOUTING}", *extra]
    return subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, env=svc.service_env(), cwd=str(svc.REPO))


def test_record_of_nothing_fails_and_names_the_keys_that_saw_no_sample(tmp_path):
    port = svc.free_port()
    quiet = svc.peer_session(listen=[svc.endpoint(port)])  # reachable, but publishing nothing
    out = tmp_path / "empty"
    try:
        proc = _record(out, port, "--duration", "1")
        _, err = proc.communicate(timeout=30)
    finally:
        quiet.close()
    assert proc.returncode == 1, err
    assert err.strip().splitlines()[-1] == (
        f"slopemap record: nothing recorded: no sample on robot/ground_cloud, robot/pose (wrong --ns or "
        f"--connect?); no bag left at {out}")
    assert "Traceback" not in err
    assert not out.exists()  # so that the same command runs once the cause is fixed


def test_record_warns_about_a_key_that_saw_no_sample_and_keeps_what_it_got(tmp_path, frames):
    port = svc.free_port()
    pub_session = svc.peer_session(listen=[svc.endpoint(port)])
    out = tmp_path / "poses-only"
    proc = _record(out, port, "--duration", "4")
    try:
        pose_pub = pub_session.declare_publisher(f"{NS}/pose")
        assert _wait_matching([pose_pub], timeout=10.0)
        for f in frames:
            pose_pub.put(wire.encode_odometry_cdr(f.pose, "odom"))
            time.sleep(0.01)
        _, err = proc.communicate(timeout=30)
    finally:
        _end(proc, pub_session)
    assert proc.returncode == 0, err
    lines = err.strip().splitlines()
    assert f"/robot/ground_cloud 0, /robot/pose {len(frames)}" in lines[-2]
    assert lines[-1] == "slopemap record: warning: no sample on robot/ground_cloud"


def test_a_recording_holds_the_sensor_extrinsics_and_replays_without_the_config(tmp_path, frames):
    """Clouds in a sensor frame, recorded with the service's extrinsic: the bag's /tf_static carries
    it, so replay places every cloud with a bare configuration."""
    cfg = ServiceConfig.model_validate({"input": {"extrinsics": {"lidar": {"translation": [0.0, 0.0, 1.5]}}}})
    bag_path = tmp_path / "rec"
    lidar_z = np.float32([0.0, 0.0, 1.5])
    recorder = _record_msgpack(cfg, bag_path, frames, lambda f: (
        wire.encode_cloud_msgpack(to_frame(f.xyz, f.pose).astype(np.float32) - lidar_z, None, f.stamp_ns, "lidar")))
    assert recorder.written_static == 1
    with open_for_replay(bag_path, ServiceConfig()) as source:
        result = replay_offline(source)
    assert result.metrics["clouds"]["processed"] == len(frames), result.metrics
