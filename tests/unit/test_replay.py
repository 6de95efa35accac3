"""`slopemap replay` offline: bags built here with rosbags' writer from a simulated drive; the
replayed map must equal the map of the same data fed straight to the core."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from slopemap import cli, wire
from slopemap.bag import BagError, BagWriter, ODOMETRY, POINTCLOUD2, POSE_STAMPED, TF_MESSAGE, tf_message_cdr
from slopemap_lab.sim.bag import BagLayout, write_drive_bag
from slopemap.config import ServiceConfig, load
from slopemap.core.mapper import SlopeMapper
from slopemap.core.pose import Pose, compose, interpolate, transform_points, yaw_quaternion
from slopemap.recording.replay import replay_offline
from slopemap.recording.opened import open_for_replay
from slopemap_lab.sim import LidarOptions, get_scene
from slopemap_lab.sim.drive import drive
from slopemap_lab.sim.lidar import to_frame

SENSOR = Pose(0, (0.6, -0.1, 1.9), yaw_quaternion(math.radians(30.0)))


@pytest.fixture(scope="module")
def frames():
    lidar = LidarOptions(rings=12, azimuth_step_deg=3.0, mount_height_m=1.9)
    return list(drive(get_scene("slopes"), seconds=1.2, lidar=lidar, seed=3))


def expected_map(frames, cloud_frame: str, sensor: Pose | None = None, cfg: ServiceConfig = ServiceConfig(),
                 vehicle_poses: list[Pose] | None = None):
    """The same clouds and poses, handed to the core directly (clouds as the bag stores them).

    ``vehicle_poses``: the pose the replay should place each frame's cloud with (default: the
    frame's own), for vehicle-frame clouds.
    """
    mapper = SlopeMapper(cfg.core)
    snap = None
    for k, f in enumerate(frames):
        vehicle = f.pose if vehicle_poses is None else vehicle_poses[k]
        if cloud_frame == "odom":
            place = None
        elif cloud_frame == "base_link":
            place = f.pose
        else:
            place = compose(f.pose, sensor)
        xyz = np.asarray(f.xyz) if place is None else to_frame(f.xyz, place)
        xyz = np.asarray(xyz, dtype=np.float32)  # the bag's FLOAT32 fields
        if cloud_frame == "base_link":
            place = vehicle
        if place is not None:
            xyz = transform_points(xyz, place)
        # A sensor-frame cloud's variance grows with the distance from that sensor.
        sensor_xy = tuple(place.position[:2]) if cloud_frame not in ("odom", "base_link") else None
        snap = mapper.update(xyz, f.roughness, vehicle, sensor_xy_m=sensor_xy)
    return snap


def assert_same_map(a, b):
    assert a is not None and b is not None
    assert (a.seq, a.origin_ix, a.origin_iy, a.shape) == (b.seq, b.origin_ix, b.origin_iy, b.shape)
    assert set(a.layers) == set(b.layers)
    for name in a.layers:
        x, y = np.asarray(a.layers[name]), np.asarray(b.layers[name])
        assert x.dtype == y.dtype, name
        assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), name


def replay(path, cfg: ServiceConfig = ServiceConfig(), **kwargs):
    with open_for_replay(path, cfg, **kwargs) as source:
        return source, replay_offline(source)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
@pytest.mark.parametrize("pose_source", ["odometry", "pose", "tf"])
def test_replayed_map_equals_core_fed_directly(tmp_path, frames, storage, pose_source):
    bag = tmp_path / "drive"
    counts = write_drive_bag(bag, frames, BagLayout(pose_source=pose_source), storage=storage)
    assert counts["/points_ground"] == len(frames)
    source, result = replay(bag)
    assert source.selection.cloud_topic == "/points_ground"
    if pose_source == "tf":
        assert source.selection.tf_frames == ("odom", "base_link")
    else:
        assert source.selection.pose_topic == "/odom"
    m = result.metrics
    assert m["clouds"] == {"received": len(frames), "processed": len(frames), "rejected": {}, "dropped": 0}
    assert_same_map(result.snapshot, expected_map(frames, "base_link"))


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_sensor_frame_clouds_use_tf_static(tmp_path, frames, storage):
    bag = tmp_path / "drive"
    write_drive_bag(bag, frames, BagLayout(pose_source="tf", cloud_frame="lidar", sensor=SENSOR), storage=storage)
    source, result = replay(bag)
    assert set(source.extrinsics) == {"lidar"}
    assert result.metrics["static_frames"] == ["lidar"]
    assert result.metrics["clouds"]["rejected"] == {}
    assert_same_map(result.snapshot, expected_map(frames, "lidar", SENSOR))


def test_map_frame_clouds_and_storage_file_path(tmp_path, frames):
    bag = tmp_path / "drive"
    write_drive_bag(bag, frames, BagLayout(cloud_frame="odom"), storage="mcap")
    _, result = replay(bag / "drive.mcap")  # the storage file alone reads too
    assert_same_map(result.snapshot, expected_map(frames, "odom"))


def _write(path: Path, items, storage="mcap"):
    with BagWriter(path, storage) as bag:
        for topic, msgtype, stamp, raw in items:
            bag.write(topic, msgtype, stamp, raw)


def _tf(parent, child, pose):
    return ("/tf", TF_MESSAGE, pose.stamp_ns, tf_message_cdr([(parent, child, pose)]))


def test_tf_chain_with_static_edges_and_explicit_frames(tmp_path, frames):
    """map -> odom moving, odom -> base_footprint moving, base_footprint -> base_link static:
    --tf odom base_link composes the moving edge with the static one below it."""
    lift = Pose(0, (0.0, 0.0, 0.25), (0.0, 0.0, 0.0, 1.0))
    items = [("/tf_static", TF_MESSAGE, 0, tf_message_cdr([("base_footprint", "base_link", lift)]))]
    for f in frames:
        footprint = dataclasses.replace(compose(f.pose, Pose(0, (0.0, 0.0, -0.25))), stamp_ns=f.stamp_ns)
        items.append(_tf("map", "odom", Pose(f.stamp_ns, (1.0, 2.0, 0.0))))
        items.append(_tf("odom", "base_footprint", footprint))
        xyz = to_frame(f.xyz, f.pose).astype(np.float32)
        items.append(("/pts", POINTCLOUD2, f.stamp_ns + 1,
                      wire.encode_cloud_cdr(xyz, f.roughness, f.stamp_ns, "base_link")))
    bag = tmp_path / "chain"
    _write(bag, items)
    # Two moving edges and no odom -> base_link... the default frames (odom, base_link) resolve.
    source, result = replay(bag)
    assert source.selection.tf_frames == ("odom", "base_link")
    assert result.metrics["clouds"]["processed"] == len(frames)
    want = expected_map(frames, "base_link")
    got = result.snapshot
    assert got.shape == want.shape and (got.origin_ix, got.origin_iy) == (want.origin_ix, want.origin_iy)
    known = np.isfinite(want.layers["slope"])
    assert np.array_equal(known, np.isfinite(got.layers["slope"]))
    assert np.allclose(got.layers["slope"][known], want.layers["slope"][known], atol=1e-4)
    # With the frames named explicitly, and a chain with two moving edges refused.
    source, _ = replay(bag, tf=["odom", "base_link"])
    assert source.tf_poser.edge == ("odom", "base_footprint")
    with pytest.raises(BagError, match="2 moving transforms"):
        replay(bag, tf=["map", "base_link"])
    with pytest.raises(BagError, match="no transform chain"):
        replay(bag, tf=["odom", "camera"])


def test_ambiguous_topics_need_options(tmp_path, frames):
    f = frames[0]
    cloud = wire.encode_cloud_cdr(f.xyz, f.roughness, f.stamp_ns, "odom")
    odom = wire.encode_odometry_cdr(f.pose, "odom")
    pose = wire.encode_pose_cdr(f.pose, "odom")
    bag = tmp_path / "two"
    _write(bag, [("/a", POINTCLOUD2, 1, cloud), ("/b", POINTCLOUD2, 2, cloud),
                 ("/odom", ODOMETRY, 0, odom), ("/pose", POSE_STAMPED, 0, pose)])
    with pytest.raises(BagError, match="2 PointCloud2 topics.*--cloud-topic"):
        replay(bag)
    with pytest.raises(BagError, match="2 pose topics.*--pose-topic"):
        replay(bag, cloud_topic="/b")
    source, result = replay(bag, cloud_topic="/b", pose_topic="/pose")
    assert result.metrics["clouds"]["processed"] == 1 and source.cfg.input.pose_type == "PoseStamped"
    with pytest.raises(BagError, match="--pose-topic /a: type sensor_msgs/msg/PointCloud2 is not"):
        replay(bag, cloud_topic="/b", pose_topic="/a")
    with pytest.raises(BagError, match="--cloud-topic /nope: no such topic"):
        replay(bag, cloud_topic="/nope")
    with pytest.raises(BagError, match="exclusive"):
        replay(bag, cloud_topic="/b", pose_topic="/pose", tf=["odom", "base_link"])


def test_several_moving_tf_edges_need_tf_option(tmp_path, frames):
    f = frames[0]
    items = [_tf("world", "a", f.pose), _tf("world", "b", f.pose),
             ("/c", POINTCLOUD2, f.stamp_ns + 1, wire.encode_cloud_cdr(f.xyz, f.roughness, f.stamp_ns, "world"))]
    bag = tmp_path / "tf2"
    _write(bag, items)
    with pytest.raises(BagError, match=r"2 moving transforms \(world a, world b\).*--tf PARENT CHILD"):
        replay(bag)
    source, result = replay(bag, tf=["world", "b"])
    assert source.cfg.input.map_frame == "world" and result.metrics["clouds"]["processed"] == 1


def _run_cli(capsys, *argv):
    code = cli.main(["replay", *map(str, argv)])
    return code, capsys.readouterr().err


def test_cli_writes_map_pngs_and_metrics(tmp_path, frames, capsys):
    bag = tmp_path / "drive"
    write_drive_bag(bag, frames, storage="sqlite3")
    out = tmp_path / "out"
    code, err = _run_cli(capsys, bag, "--out", out, "--png-every", "0.5")
    assert code == 0, err
    assert f"{len(frames)}/{len(frames)} clouds mapped" in err
    names = sorted(p.name for p in out.iterdir())
    assert {"map.msgpack", "map.png", "metrics.json"} <= set(names)
    assert [n for n in names if n.startswith("map_")] == ["map_00000.5s.png", "map_00001.0s.png"]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["clouds"]["processed"] == len(frames)
    assert set(metrics["update_ms"]) == {"p50", "p95", "max"}
    assert metrics["update_ms"]["p50"] <= metrics["update_ms"]["p95"] <= metrics["update_ms"]["max"]
    gm = wire.decode_grid_map_msgpack((out / "map.msgpack").read_bytes())
    want = expected_map(frames, "base_link")
    arrays = wire.grid_map_arrays(gm)
    assert np.array_equal(arrays["slope"], want.layers["slope"], equal_nan=True)
    assert np.array_equal(arrays["cost"], want.layers["cost"])
    # not a TTY: short plain lines, the last for the whole bag
    lines = [ln for ln in err.splitlines() if ln.startswith("replay: ")]
    total = f"{frames[-1].stamp_ns / 1e9 - frames[0].stamp_ns / 1e9:.1f}"
    assert 1 <= len(lines) <= 5 and lines[-1].startswith(f"replay: {total}/{total} s in")
    assert lines[-1].endswith(f"{len(frames)} clouds")


def _bad(capsys, *argv):
    code, err = _run_cli(capsys, *argv, "-q")
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("slopemap replay: "), err
    assert "Traceback" not in err
    return lines[0]


def test_bad_bags_end_in_one_line_and_exit_2(tmp_path, frames, capsys):
    assert "no such file" in _bad(capsys, tmp_path / "missing")
    (tmp_path / "folder").mkdir()
    assert "no metadata.yaml" in _bad(capsys, tmp_path / "folder")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"this is not a bag at all" * 10)
    assert "cannot open" in _bad(capsys, junk)
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    assert "cannot open" in _bad(capsys, text)
    # truncated storage files, both kinds
    for storage, suffix in (("mcap", ".mcap"), ("sqlite3", ".db3")):
        bag = tmp_path / f"cut-{storage}"
        write_drive_bag(bag, frames, storage=storage)
        data = (bag / f"{bag.name}{suffix}").read_bytes()
        (bag / f"{bag.name}{suffix}").write_bytes(data[: len(data) // 2])
        line = _bad(capsys, bag, "--out", tmp_path / "o")
        assert str(bag) in line
    # a bag without the needed topics, or with an unknown cloud topic type
    f = frames[0]
    only_poses = tmp_path / "poses"
    _write(only_poses, [("/odom", ODOMETRY, 0, wire.encode_odometry_cdr(f.pose, "odom"))])
    assert "no sensor_msgs/msg/PointCloud2 topic" in _bad(capsys, only_poses)
    only_clouds = tmp_path / "clouds"
    _write(only_clouds, [("/c", POINTCLOUD2, 0, wire.encode_cloud_cdr(f.xyz, None, 0, "odom")),
                         ("/m", "nav_msgs/msg/OccupancyGrid", 0,
                          wire.encode_occupancy_grid_cdr(expected_map(frames[:1], "odom"), "odom"))])
    assert "no pose source" in _bad(capsys, only_clouds)
    assert "--cloud-topic /m: type nav_msgs/msg/OccupancyGrid is not" in _bad(capsys, only_clouds,
                                                                              "--cloud-topic", "/m")
    assert "--tf: the bag has no /tf topic" in _bad(capsys, only_clouds, "--tf", "odom", "base_link")


def test_clouds_without_a_close_pose_are_counted_not_guessed(tmp_path, frames):
    """Poses on every 5th frame only (0.5 s apart) with a max gap of 0.2 s, tolerance 0.1 s: clouds
    far from both are rejected. (The derived max gap, 3 periods once observed, would bridge them.)"""
    bag = tmp_path / "sparse"
    write_drive_bag(bag, frames, BagLayout(pose_rate_div=5))
    _, result = replay(bag, load(environ={}, flags={"input.pose_max_gap_ms": 200.0}).config)
    clouds = result.metrics["clouds"]
    assert clouds["processed"] >= 3  # frames 0, 5, 10 have their own pose
    assert set(clouds["rejected"]) == {"no_pose"}
    assert clouds["processed"] + clouds["rejected"]["no_pose"] == len(frames)


def test_clouds_between_5_hz_poses_are_interpolated_like_the_service_would(tmp_path, frames):
    """Poses on every 2nd frame (5 Hz): each cloud between two is held until the next pose is read,
    then placed by interpolation, as the service does when it waits for that pose."""
    bag = tmp_path / "slow-poses"
    write_drive_bag(bag, frames, BagLayout(pose_rate_div=2))
    _, result = replay(bag)
    clouds = result.metrics["clouds"]
    assert clouds == {"received": len(frames), "processed": len(frames), "rejected": {}, "dropped": 0}
    places = [f.pose if k % 2 == 0 else interpolate(frames[k - 1].pose, frames[k + 1].pose, f.stamp_ns)
              for k, f in enumerate(frames)]
    assert len(frames) % 2 == 1  # the last cloud has its own pose
    assert_same_map(result.snapshot, expected_map(frames, "base_link", vehicle_poses=places))


@pytest.mark.parametrize(("flag", "value"), [("--wait", "-1"), ("--wait", "inf"), ("--rate", "nan"),
                                             ("--rate", "-0.5"), ("--png-every", "nan"), ("--scale", "0")])
def test_out_of_range_numbers_end_in_one_line_and_exit_2(tmp_path, frames, capsys, flag, value):
    bag = tmp_path / "drive"
    write_drive_bag(bag, frames[:2])
    line = _bad(capsys, bag, flag, value, "--out", tmp_path / "out")
    assert line.startswith(f"slopemap replay: {flag} must be ") and line.endswith(f"got {value}")
    assert not (tmp_path / "out").exists()


def test_an_out_folder_with_other_files_is_refused_without_force(tmp_path, frames, capsys):
    bag = tmp_path / "drive"
    write_drive_bag(bag, frames[:3])
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    (out / "map_00009.5s.png").write_bytes(b"an earlier run's")
    line = _bad(capsys, bag, "--out", out)
    assert f"--out {out} holds files replay did not write (notes.txt)" in line and "--force" in line
    assert sorted(p.name for p in out.iterdir()) == ["map_00009.5s.png", "notes.txt"]  # untouched
    code, err = _run_cli(capsys, bag, "--out", out, "--force", "-q")
    assert code == 0, err
    # replay's old PNG is gone, the other file is kept
    assert sorted(p.name for p in out.iterdir()) == ["map.msgpack", "map.png", "metrics.json", "notes.txt"]


def test_an_earlier_runs_files_are_replaced_without_force(tmp_path, frames, capsys):
    bag = tmp_path / "drive"
    write_drive_bag(bag, frames)
    out = tmp_path / "out"
    code, err = _run_cli(capsys, bag, "--out", out, "--png-every", "0.5", "-q")
    assert code == 0, err
    assert "map_00001.0s.png" in {p.name for p in out.iterdir()}
    code, err = _run_cli(capsys, bag, "--out", out, "-q")  # no PNGs along the way this time
    assert code == 0, err
    assert sorted(p.name for p in out.iterdir()) == ["map.msgpack", "map.png", "metrics.json"]


def test_a_first_cloud_logged_just_before_the_first_pose_is_still_placed(tmp_path, frames):
    """A recorder logs samples as they arrive, so the first cloud may come a moment before the
    first pose: offline, it waits the pose tolerance for that pose instead of being refused."""
    bag = tmp_path / "early-cloud"
    with BagWriter(bag, "mcap") as w:
        for k, f in enumerate(frames):
            cloud = wire.encode_cloud_cdr(np.asarray(f.xyz, np.float32), f.roughness, f.stamp_ns, "odom")
            pose = wire.encode_odometry_cdr(f.pose, "odom", "base_link")
            pose_log = f.stamp_ns + (5_000_000 if k == 0 else 0)  # the first pose logged 5 ms late
            w.write("/odom", ODOMETRY, pose_log, pose)
            w.write("/points", POINTCLOUD2, f.stamp_ns + 1, cloud)
    with open_for_replay(bag, ServiceConfig()) as source:
        result = replay_offline(source)
    assert result.metrics["clouds"]["processed"] == len(frames), result.metrics


def test_the_final_maps_title_names_the_bag_and_its_time_span(tmp_path, frames):
    from slopemap.recording.replay import final_map_title

    write_drive_bag(tmp_path / "field-drive", frames, BagLayout())
    with open_for_replay(tmp_path / "field-drive", ServiceConfig()) as source:
        result = replay_offline(source)
    title = final_map_title(result.metrics, result.snapshot)
    assert result.metrics["bag_start_ns"] == frames[0].stamp_ns  # the bag's first message: its first pose
    assert title.startswith(f"field-drive: final map, seq {result.snapshot.seq}, at ")
    assert f"+ {result.metrics['bag_duration_s']:.1f} s" in title and " UTC " in title
