"""ROS 2 CDR input as zenoh-bridge-ros2dds delivers it (no encoding set): PointCloud2 in the
vehicle frame and nav_msgs/Odometry poses; plus the publication rate limit."""

from __future__ import annotations

import math
import time

import numpy as np

import svc
from slopemap import wire
from slopemap.core.pose import Pose, transform_points, yaw_quaternion

NS = "robot"


def test_cdr_vehicle_frame_cloud_with_odometry_and_rate_limit(service):
    proc, session = service("--set", "input.pose_type=Odometry", "--set", "publish.min_period_s=30",
                            "--set", "publish.status_period_s=0.2")
    costmaps = svc.Collector()
    status = svc.Collector()
    subs = [session.declare_subscriber(f"{NS}/slope_map/costmap", costmaps),
            session.declare_subscriber(f"{NS}/slope_map/status", status)]
    time.sleep(0.3)
    # the vehicle at (5, -3) facing +y; a ramp rising 10 deg towards map +x, given in the vehicle frame
    yaw = math.pi / 2
    t = time.time_ns()
    vehicle = Pose(t, (5.0, -3.0, 0.0), yaw_quaternion(yaw))
    ramp_map = svc.ramp_cloud(centre=(5.0, -3.0), step_m=0.12)
    inverse = Pose(t, (0.0, 0.0, 0.0), yaw_quaternion(-yaw))
    ramp_vehicle = transform_points(ramp_map - np.array([5.0, -3.0, 0.0]), inverse).astype(np.float32)
    for i in range(2):
        stamp = t + i * 100_000_000
        for dt in (-50_000_000, 50_000_000):
            session.put(f"{NS}/pose", wire.encode_odometry_cdr(Pose(stamp + dt, vehicle.position, vehicle.orientation),
                                                                "odom"))
        time.sleep(0.05)
        session.put(f"{NS}/ground_cloud", wire.encode_cloud_cdr(ramp_vehicle, None, stamp, "base_link"))
        time.sleep(0.4)

    def done():
        st = status.latest_status()
        return st if st and st.counters["clouds_processed"] == 2 else None

    st = svc.wait_for(done, timeout=10)
    assert st, status.latest_status()
    assert st.counters["publications"] == 1
    assert st.counters["publications_skipped_rate_limit"] == 1
    assert len(costmaps.items()) == 1  # rate-limited: the second update was not published
    replies = svc.get_latest(session, f"{NS}/slope_map/latest", "layers=slope,slope_dir")
    gm = wire.decode_grid_map_msgpack(replies[0].ok.payload.to_bytes())
    assert gm.seq == 2  # ... but the queryable serves the newest map
    arrays = wire.grid_map_arrays(gm)
    rows, cols = gm.shape
    yy, xx = np.mgrid[0:rows, 0:cols]
    x = gm.origin.x + (xx + 0.5) * gm.resolution
    y = gm.origin.y + (yy + 0.5) * gm.resolution
    inner = (np.abs(x - 5.0) < 12) & (np.abs(y + 3.0) < 12)
    slope = np.degrees(arrays["slope"][inner])
    assert np.all(np.isfinite(slope))
    assert np.max(np.abs(slope - 10.0)) < 0.5
    assert np.max(np.abs(np.degrees(arrays["slope_dir"][inner]))) < 2.0
    assert gm.vehicle.position.x == 5.0 and gm.vehicle.position.y == -3.0
    for sub in subs:
        sub.undeclare()
    assert proc.stop() == 0
