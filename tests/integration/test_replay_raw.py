"""A bag of raw scans replays as the live service maps it: each cloud topic read as its configured
source (raw ones segmented), offline and through ``replay --publish --rate 0`` alike."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import svc
from slopemap import wire
from slopemap.config import ServiceConfig, read_toml, validate
from slopemap.core import layers
from slopemap.core.pose import Pose
from slopemap.recording.opened import open_for_replay
from slopemap.recording.replay import replay_offline
from slopemap_lab.sim import LidarOptions
from slopemap_lab.sim.bag import BagLayout, write_drive_bag
from slopemap_lab.sim.drive import Drive
from slopemap_lab.sim.objects import get_object_scene, raw_frames
from test_replay_publish import NS, service_endpoint

pytestmark = pytest.mark.serial  # bounds time or rate: run with nothing beside it (Makefile, test)

LIDAR = LidarOptions(rings=16, azimuth_step_deg=2.0)
MOUNT = Pose(0, (0.0, 0.0, LIDAR.mount_height_m))
RAW_TOML = f"""
[[input.clouds]]
key = "{{ns}}/lidar"
name = "lidar"
kind = "raw"
topic = "/lidar/points"
extrinsic = {{ translation = [0.0, 0.0, {LIDAR.mount_height_m}] }}

[core.obstacles]
enabled = true
"""


@pytest.fixture(scope="module")
def raw_bag(tmp_path_factory):
    """A second of the street with parked cars as whole scans in the sensor's frame, the mount on /tf_static."""
    drive = Drive(get_object_scene("street_objects"), speed_mps=3.0, lidar=LIDAR, seed=3)
    frames = list(raw_frames(drive, 1.0))
    bag = tmp_path_factory.mktemp("raw") / "drive"
    write_drive_bag(bag, frames, BagLayout(cloud_frame="lidar", sensor=MOUNT, cloud_topic="/lidar/points"))
    return bag, len(frames)


@pytest.fixture(scope="module")
def raw_config(tmp_path_factory):
    path = tmp_path_factory.mktemp("cfg") / "raw.toml"
    path.write_text(RAW_TOML)
    return path


def offline(bag, cfg):
    with open_for_replay(bag, cfg) as source:
        return source.routes, replay_offline(source)


def test_offline_replay_segments_a_raw_source_as_the_service_does(raw_bag, raw_config):
    bag, n = raw_bag
    routes, raw = offline(bag, validate(read_toml(str(raw_config))))
    assert routes["/lidar/points"].kind == "raw"
    assert raw.metrics["clouds"]["processed"] == n
    _, whole = offline(bag, ServiceConfig())  # the scans mapped as if they were ground
    obstacle = raw.snapshot.layers[layers.OBSTACLE] == 1
    assert obstacle.sum() > 20  # the parked cars, poles and wall, off the slope map
    assert not np.array_equal(raw.snapshot.layers[layers.SLOPE], whole.snapshot.layers[layers.SLOPE], equal_nan=True)
    # The cars' sides, mapped as ground, are walls of lethal slope; segmented, the flat street stays free.
    assert flat_lethal_fraction(raw.snapshot) <= min(0.02, flat_lethal_fraction(whole.snapshot) / 2)


def flat_lethal_fraction(snapshot) -> float:
    """The fraction of the known cells on flat ground (truth < 5 deg, off the objects) called lethal."""
    scene = get_object_scene("street_objects")
    where = (snapshot.origin_ix, snapshot.origin_iy, snapshot.shape, snapshot.resolution_m)
    flat = (scene.truth(*where)[layers.SLOPE] < np.radians(5.0)) & ~scene.object_footprint(*where)
    lethal = snapshot.layers[layers.LETHAL]
    known = flat & (lethal != layers.UNKNOWN_U8)
    return float((lethal[known] == 1).mean())


def test_a_bag_topic_no_source_reads_is_refused_naming_the_topics(raw_bag, tmp_path):
    bag, _ = raw_bag
    path = tmp_path / "other.toml"
    path.write_text(RAW_TOML.replace('topic = "/lidar/points"', 'topic = "/front/points"')
                    + '\n[[input.clouds]]\nkey = "{ns}/rear"\nkind = "raw"\n')
    run = subprocess.run([sys.executable, "-m", "slopemap", "replay", str(bag), "--config", str(path),
                          "--out", str(tmp_path / "out")], env=svc.service_env(), cwd=svc.REPO,
                         capture_output=True, text=True, timeout=60)
    assert run.returncode != 0
    assert "/lidar/points" in run.stderr and "input.clouds[].topic" in run.stderr, run.stderr


def test_a_raw_bag_published_at_rate_0_maps_in_the_service_as_offline(service, raw_bag, raw_config, tmp_path):
    bag, n = raw_bag
    proc, session = service("--config", str(raw_config), "--set", "publish.status_period_s=0.05",
                            "--set", "publish.stale_after_s=0")
    run = subprocess.run([sys.executable, "-m", "slopemap", "replay", str(bag), "--publish", "--rate", "0", "-q",
                          "--config", str(raw_config), "--mode", "peer", "--connect", service_endpoint(proc),
                          "--set", f"zenoh.overrides={svc.NO_SCOUTING}"],
                         env=svc.service_env(), cwd=svc.REPO, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr + proc.log_text()
    assert f"published {n} clouds on {NS}/lidar" in run.stderr, run.stderr
    _, want = offline(bag, validate(read_toml(str(raw_config))))
    gm = wire.decode_grid_map_msgpack(svc.get_latest(session, f"{NS}/slope_map/latest", "format=msgpack")[0]
                                      .ok.payload.to_bytes())
    assert gm.seq == want.snapshot.seq == n
    arrays = wire.grid_map_arrays(gm)
    assert set(want.snapshot.layers) <= set(arrays)
    for name, array in want.snapshot.layers.items():
        assert np.array_equal(arrays[name], array, equal_nan=array.dtype.kind == "f"), name
