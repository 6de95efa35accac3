"""`slopemap replay --publish` with slow and fast pose streams: every cloud is placed, as offline.

Clouds at 10 Hz with poses at 5 Hz overtake the pose after them, so the service must wait for it
(longer than the tolerance) and interpolate across a 200 ms gap; the offline replay of the same bag
holds each cloud in bag time by the same rule, so the two maps agree bit for bit.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import svc
from slopemap import wire
from slopemap.client.status import StatusWatch
from slopemap.config import ServiceConfig
from slopemap.recording.replay import replay_offline
from slopemap.recording.opened import open_for_replay
from slopemap_lab.sim import LidarOptions, get_scene
from slopemap_lab.sim.bag import BagLayout, write_drive_bag
from slopemap_lab.sim.drive import drive
from test_replay_publish import NS, service_endpoint, warm_up

pytestmark = pytest.mark.serial  # bounds time or rate: run with nothing beside it (Makefile, test)

#: pose rate in bag time, Hz -> (cloud rate, Hz; a pose for every n-th cloud; replay rate). The 50 Hz
#: stream goes out at a quarter speed: the pose logic runs on stamps, and 50 (or at half speed 25)
#: clouds a second in wall time test whether a shared 2-core machine keeps up, which the benchmarks
#: measure instead; at half speed one cloud in 150 was now and then overwritten under load.
POSE_STREAMS = {5: (10.0, 2, "1"), 10: (10.0, 1, "1"), 50: (50.0, 1, "0.25")}
LIDAR = LidarOptions(rings=12, azimuth_step_deg=3.0)
DRIVE_S = 3.0


def replay_cli(*argv: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess:
    """``slopemap replay ARGV`` as a child process of this checkout."""
    return subprocess.run([sys.executable, "-m", "slopemap", "replay", *argv], env=svc.service_env(), cwd=svc.REPO,
                          capture_output=True, text=True, timeout=timeout_s)


def offline_snapshot(bag):
    with open_for_replay(bag, ServiceConfig()) as source:
        return replay_offline(source)


def publish_bag(service, tmp_path, pose_hz: int, rate: str, status_period_s: float):
    """A bag of the slopes drive with poses at ``pose_hz`` published at ``rate`` into a fresh
    service; ``(proc, session, status collector, clouds handled before, frames, the run)``."""
    cloud_hz, pose_rate_div, _ = POSE_STREAMS[pose_hz]
    frames = list(drive(get_scene("slopes"), seconds=DRIVE_S, lidar=LIDAR, lidar_rate_hz=cloud_hz, seed=11))
    bag = tmp_path / "drive"
    write_drive_bag(bag, frames, BagLayout(pose_rate_div=pose_rate_div))
    # Never stale: the cost layer is compared as mapped, not as the stale view of it.
    proc, session = service("--set", f"publish.status_period_s={status_period_s}", "--set", "publish.stale_after_s=0")
    status = svc.Collector()
    status.subscriber = session.declare_subscriber(f"{NS}/slope_map/status", status)  # kept alive with it
    warm = warm_up(proc, session, status, frames[0])
    run = replay_cli(str(bag), "--publish", "--rate", rate, "-q", "--mode", "peer", "--connect",
                     service_endpoint(proc), "--set", f"zenoh.overrides={svc.NO_SCOUTING}")
    assert run.returncode == 0, run.stderr
    return proc, session, status, warm, frames, bag, run


@pytest.mark.parametrize("pose_hz", sorted(POSE_STREAMS), ids=lambda hz: f"poses-{hz}hz")
def test_every_published_cloud_is_placed_as_offline_whatever_the_pose_rate(service, tmp_path, pose_hz):
    proc, session, status, warm, frames, bag, run = publish_bag(service, tmp_path, pose_hz, POSE_STREAMS[pose_hz][2], 0.1)
    st = svc.wait_for(lambda: (s := status.latest_status()) and StatusWatch.handled(s) >= warm + len(frames) and s,
                      timeout=5)
    assert st, (status.latest_status(), proc.log_text())
    counters = st.counters
    refused = {k: v for k, v in counters.items() if k.startswith("clouds_rejected_") and v}
    mapped = counters["clouds_processed"] - warm
    print(f"poses at {pose_hz} Hz: {mapped} of {len(frames)} clouds mapped, refused {refused or 'none'}, "
          f"dropped {counters['clouds_dropped_overload']}, waited {counters.get('clouds_waited_for_pose', 0)}, "
          f"wait timeouts {counters.get('clouds_pose_wait_timeouts', 0)}")
    assert refused == {} and counters["clouds_dropped_overload"] == 0, counters
    assert mapped == len(frames), counters

    want = offline_snapshot(bag)
    assert want.metrics["clouds"]["processed"] == len(frames)
    replies = svc.get_latest(session, f"{NS}/slope_map/latest", "format=msgpack")
    gm = wire.decode_grid_map_msgpack(replies[0].ok.payload.to_bytes())
    assert gm.seq == want.snapshot.seq == len(frames)
    assert (gm.shape[0], gm.shape[1]) == want.snapshot.shape
    arrays = wire.grid_map_arrays(gm)
    for name, array in want.snapshot.layers.items():
        assert np.array_equal(arrays[name], array, equal_nan=array.dtype.kind == "f"), name


def test_rate_0_paces_to_the_service_so_every_cloud_is_mapped(service, tmp_path):
    """As fast as possible through the latest-only slot would drop most clouds; paced to the
    service's Status, none is dropped and the map is the offline one (5 Hz poses: clouds held
    until the pose after them has gone out)."""
    proc, session, status, warm, frames, bag, run = publish_bag(service, tmp_path, 5, "0", 0.05)
    assert f"published {len(frames)} clouds" in run.stderr
    assert f"paced to the service's Status on {NS}/slope_map/status (each cloud handled before the next)" \
        in run.stderr
    st = svc.wait_for(lambda: (s := status.latest_status()) and StatusWatch.handled(s) >= warm + len(frames) and s,
                      timeout=5)
    assert st, (status.latest_status(), proc.log_text())
    counters = st.counters
    print(f"--rate 0: {counters['clouds_processed'] - warm} of {len(frames)} clouds mapped, "
          f"dropped {counters['clouds_dropped_overload']}")
    assert counters["clouds_processed"] == warm + len(frames) and counters["clouds_dropped_overload"] == 0, counters
    want = offline_snapshot(bag).snapshot
    gm = wire.decode_grid_map_msgpack(svc.get_latest(session, f"{NS}/slope_map/latest", "format=msgpack")[0].ok.payload
                             .to_bytes())
    arrays = wire.grid_map_arrays(gm)
    for name, array in want.layers.items():
        assert np.array_equal(arrays[name], array, equal_nan=array.dtype.kind == "f"), name
