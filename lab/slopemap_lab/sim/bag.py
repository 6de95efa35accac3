"""A bag of a simulated drive, to try ``slopemap replay`` (and test it) without a vehicle."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from slopemap.bag import (
    ODOMETRY,
    POINTCLOUD2,
    POSE_STAMPED,
    TF_MESSAGE,
    TF_STATIC_TOPIC,
    TF_TOPIC,
    BagWriter,
    tf_message_cdr,
)
from slopemap.core.pose import Pose, compose
from slopemap_lab.sim.lidar import to_frame
from slopemap.wire import cdr


def write_drive_bag(path: str | Path, frames: Iterable[Any], *, storage: str = "mcap", pose_source: str = "odometry",
                    cloud_frame: str = "base_link", sensor: Pose | None = None, map_frame: str = "odom",
                    vehicle_frame: str = "base_link", cloud_topic: str = "/points_ground",
                    pose_topic: str = "/odom", pose_rate_div: int = 1, cloud_latency_s: float = 0.0) -> dict[str, int]:
    """Write simulated frames (:class:`slopemap_lab.sim.Frame`: map-frame clouds, reported poses) as a bag.

    Args:
        frames: the drive's frames.
        pose_source: ``"odometry"`` (nav_msgs/Odometry on ``pose_topic``), ``"pose"``
            (geometry_msgs/PoseStamped on ``pose_topic``) or ``"tf"`` (``map_frame -> vehicle_frame``
            on /tf).
        cloud_frame: ``map_frame``, ``vehicle_frame`` or a sensor frame; a sensor frame needs
            ``sensor`` (its pose in the vehicle frame), written once to /tf_static.
        pose_rate_div: write a pose for every n-th frame only (>= 1), to test interpolation gaps.
        cloud_latency_s: log each cloud this long after its stamp (a driver publishes a scan
            after it ends); 0: 1 ns after its pose.

    Each frame's pose is logged at the frame's stamp, its cloud after it. Returns the message
    count per topic.
    """
    if pose_source not in ("odometry", "pose", "tf"):
        raise ValueError(f"pose_source must be 'odometry', 'pose' or 'tf', got {pose_source!r}")
    if cloud_frame not in (map_frame, vehicle_frame) and sensor is None:
        raise ValueError(f"cloud_frame {cloud_frame!r} is a sensor frame: give its pose as sensor=")
    with BagWriter(path, storage) as bag:
        first = True
        for k, frame in enumerate(frames):
            stamp = int(frame.stamp_ns)
            if first and sensor is not None:
                bag.write(TF_STATIC_TOPIC, TF_MESSAGE, stamp,
                          tf_message_cdr([(vehicle_frame, cloud_frame, dataclasses.replace(sensor, stamp_ns=stamp))]))
            first = False
            if k % max(1, pose_rate_div) == 0:
                pose = frame.pose
                if pose_source == "odometry":
                    bag.write(pose_topic, ODOMETRY, stamp, cdr.encode_odometry_cdr(pose, map_frame, vehicle_frame))
                elif pose_source == "pose":
                    bag.write(pose_topic, POSE_STAMPED, stamp, cdr.encode_pose_cdr(pose, map_frame))
                else:
                    bag.write(TF_TOPIC, TF_MESSAGE, stamp, tf_message_cdr([(map_frame, vehicle_frame, pose)]))
            xyz = np.asarray(frame.xyz)
            if cloud_frame == vehicle_frame:
                xyz = to_frame(xyz, frame.pose)
            elif cloud_frame != map_frame:
                xyz = to_frame(xyz, compose(frame.pose, sensor))  # type: ignore[arg-type]
            bag.write(cloud_topic, POINTCLOUD2, stamp + max(1, int(round(cloud_latency_s * 1e9))),
                      cdr.encode_cloud_cdr(np.asarray(xyz, dtype=np.float32), frame.roughness, stamp, cloud_frame))
        return dict(bag.counts)
