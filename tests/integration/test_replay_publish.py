"""`slopemap replay --publish` into a running service: the service's map equals the offline replay."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

import svc
from slopemap import cli, wire
from slopemap_lab.sim.bag import BagLayout, write_drive_bag
from slopemap.core import layers
from slopemap.config import ServiceConfig
from slopemap.core.pose import Pose
from slopemap.recording.replay import replay_offline
from slopemap.recording.opened import open_for_replay
from slopemap_lab.sim import LidarOptions, get_scene
from slopemap_lab.sim.drive import drive

pytestmark = pytest.mark.serial  # bounds time or rate: run with nothing beside it (Makefile, test)

NS = "robot"


@pytest.fixture(scope="module")
def frames():
    lidar = LidarOptions(rings=12, azimuth_step_deg=3.0)
    return list(drive(get_scene("berms"), seconds=0.9, lidar=lidar, seed=5))


def offline(bag):
    with open_for_replay(bag, ServiceConfig()) as source:
        return replay_offline(source).snapshot


@pytest.mark.parametrize(("pose_source", "extra"), [("odometry", []), ("tf", ["--tf-format", "cdr"])],
                         ids=["odometry-raw-cdr", "tf-as-cdr-posestamped"])
def test_published_bag_maps_in_the_service_as_offline(service, tmp_path, frames, capsys, pose_source, extra):
    proc, session = service("--set", "publish.status_period_s=0.1")
    status = svc.Collector()
    sub = session.declare_subscriber(f"{NS}/slope_map/status", status)  # noqa: F841
    warm = warm_up(proc, session, status, frames[0])

    bag = tmp_path / "drive"
    write_drive_bag(bag, frames, BagLayout(pose_source=pose_source, cloud_latency_s=0.05), storage="mcap")
    # Half real time: a loaded CI machine must still keep up, or drops would change the map.
    code = cli.main(["replay", str(bag), "--publish", "--rate", "0.5", "-q", "--mode", "peer",
                     "--connect", service_endpoint(proc), "--set", f"zenoh.overrides={svc.NO_SCOUTING}", *extra])
    err = capsys.readouterr().err
    assert code == 0, err
    assert f"published {len(frames)} clouds on {NS}/ground_cloud and {len(frames)} poses on {NS}/pose" in err

    def processed():
        st = status.latest_status()
        return st if st and st.counters["clouds_processed"] == len(frames) + warm else None

    st = svc.wait_for(processed, timeout=5)
    assert st, (status.latest_status(), proc.log_text())
    counters = st.counters
    assert counters["clouds_dropped_overload"] == 0 and counters.get("map_resets_time_backwards") == 1, counters
    replies = svc.get_latest(session, f"{NS}/slope_map/latest", "format=msgpack")
    gm = wire.decode_grid_map_msgpack(replies[0].ok.payload.to_bytes())
    assert gm.seq == len(frames)
    want = offline(bag)
    assert (gm.shape[0], gm.shape[1]) == want.shape
    assert (gm.origin.x, gm.origin.y) == pytest.approx(want.origin_m)
    arrays = wire.grid_map_arrays(gm)
    for name, array in want.layers.items():
        got = arrays[name]
        if name in (layers.COST, layers.LETHAL) and not np.array_equal(got, array):
            # a map left without clouds for a while is served stale: cost and lethal all unknown
            assert not layers.is_known(name, got).any(), name
            continue
        assert np.array_equal(got, array, equal_nan=array.dtype.kind == "f"), name


def warm_up(proc, session, status: svc.Collector, f0) -> int:
    """Warm the service up (its first update is slow) with frame ``f0``'s cloud 100 s later than the
    bag: the bag's first pose then goes back in time, which resets the map, as when a replay
    restarts. Returns the clouds the service has processed so far."""
    later = dataclasses.replace(f0.pose, stamp_ns=f0.stamp_ns + 100 * 10**9)
    for _ in range(20):  # until the service's subscriptions are known here
        session.put(f"{NS}/pose", wire.encode_odometry_cdr(later, "odom"))
        time.sleep(0.05)
        session.put(f"{NS}/ground_cloud", wire.encode_cloud_cdr(f0.xyz, f0.roughness, later.stamp_ns, "odom"))
        if svc.wait_for(lambda: (st := status.latest_status()) and st.counters["clouds_processed"] >= 1, 1.0):
            break
    warm = status.latest_status().counters["clouds_processed"]
    assert warm >= 1, proc.log_text()
    return warm


def service_endpoint(proc) -> str:
    """The endpoint the fixture made the service listen on (its command line)."""
    args = proc.proc.args
    return args[args.index("--listen") + 1]


def test_publish_into_a_service_that_refuses_the_clouds_exits_1_saying_why(service, tmp_path, frames, capsys):
    # The service knows no frame base_link (its vehicle frame is named otherwise): every cloud is refused.
    proc, session = service("--set", "publish.status_period_s=0.1", "--set", "input.vehicle_frame=chassis")
    bag = tmp_path / "drive"
    write_drive_bag(bag, frames, BagLayout(cloud_latency_s=0.05), storage="mcap")
    code = cli.main(["replay", str(bag), "--publish", "--rate", "0", "-q", "--mode", "peer",
                     "--connect", service_endpoint(proc), "--set", f"zenoh.overrides={svc.NO_SCOUTING}"])
    err = capsys.readouterr().err
    assert code == 1, err
    n = len(frames)
    assert f"the service refused {n} of the {n} clouds (unknown_frame {n}) and mapped 0" in err, err


SENSOR = Pose(0, (0.6, -0.1, 1.9), (0.0, 0.0, 0.0, 1.0))


def publish_sensor_bag(service, tmp_path, frames, capsys, *serve_flags: str) -> tuple[int, str]:
    """A bag whose clouds are in the sensor frame ``lidar`` (its extrinsic on /tf_static) published
    at ``--rate 0`` into a service started with ``serve_flags``: ``(exit code, stderr)``."""
    proc, _ = service("--set", "publish.status_period_s=0.1", *serve_flags)
    bag = tmp_path / "drive"
    write_drive_bag(bag, frames, BagLayout(cloud_frame="lidar", sensor=SENSOR, cloud_latency_s=0.05), storage="mcap")
    code = cli.main(["replay", str(bag), "--publish", "--rate", "0", "-q", "--mode", "peer",
                     "--connect", service_endpoint(proc), "--set", f"zenoh.overrides={svc.NO_SCOUTING}"])
    return code, capsys.readouterr().err


def test_publish_into_a_service_that_has_the_extrinsic_says_nothing_of_extrinsics(service, tmp_path, frames, capsys):
    toml = tmp_path / "service.toml"
    toml.write_text("[input.extrinsics.lidar]\ntranslation = [0.6, -0.1, 1.9]\n")
    code, err = publish_sensor_bag(service, tmp_path, frames, capsys, "--config", str(toml))
    assert code == 0, err
    assert "extrinsic" not in err and "sensor frame" not in err, err


def test_publish_into_a_service_without_the_extrinsic_gives_it_from_the_bag(service, tmp_path, frames, capsys):
    code, err = publish_sensor_bag(service, tmp_path, frames, capsys)
    assert code == 1, err
    assert "unknown_frame" in err and "[input.extrinsics.lidar]" in err, err
    assert "translation = [0.6, -0.1, 1.9]" in err, err
