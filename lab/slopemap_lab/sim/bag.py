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


@dataclasses.dataclass(frozen=True)
class BagLayout:
    """How :func:`write_drive_bag` lays a drive out in a bag: the frames, the topics, the pose
    messages and their timing.

    Attributes:
        pose_source: ``"odometry"`` (nav_msgs/Odometry on ``pose_topic``), ``"pose"``
            (geometry_msgs/PoseStamped on ``pose_topic``) or ``"tf"`` (``map_frame -> vehicle_frame``
            on /tf).
        cloud_frame: ``map_frame``, ``vehicle_frame`` or a sensor frame; a sensor frame needs
            ``sensor`` (its pose in the vehicle frame), written once to /tf_static.
        sensor: the sensor's pose in the vehicle frame (for a sensor ``cloud_frame``).
        map_frame, vehicle_frame: the poses' frames.
        cloud_topic, pose_topic: where the clouds and (unless on /tf) the poses go.
        pose_rate_div: write a pose for every n-th frame only (>= 1), to test interpolation gaps.
        cloud_latency_s: log each cloud this long after its stamp (a driver publishes a scan
            after it ends); 0: 1 ns after its pose.
    """

    pose_source: str = "odometry"
    cloud_frame: str = "base_link"
    sensor: Pose | None = None
    map_frame: str = "odom"
    vehicle_frame: str = "base_link"
    cloud_topic: str = "/points_ground"
    pose_topic: str = "/odom"
    pose_rate_div: int = 1
    cloud_latency_s: float = 0.0

    def __post_init__(self) -> None:
        if self.pose_source not in ("odometry", "pose", "tf"):
            raise ValueError(f"pose_source must be 'odometry', 'pose' or 'tf', got {self.pose_source!r}")
        if self.cloud_frame not in (self.map_frame, self.vehicle_frame) and self.sensor is None:
            raise ValueError(f"cloud_frame {self.cloud_frame!r} is a sensor frame: give its pose as sensor=")


def write_drive_bag(path: str | Path, frames: Iterable[Any], layout: BagLayout = BagLayout(), *,
                    storage: str = "mcap") -> dict[str, int]:
    """Write simulated frames (:class:`slopemap_lab.sim.Frame`: map-frame clouds, reported poses) as a bag.

    Args:
        frames: the drive's frames.
        layout: the frames, topics and pose messages (:class:`BagLayout`).
        storage: the bag's storage, ``"mcap"`` or ``"sqlite3"``.

    Each frame's pose is logged at the frame's stamp, its cloud after it. Returns the message
    count per topic.
    """
    lay = layout
    map_frame, vehicle_frame, cloud_frame, sensor = lay.map_frame, lay.vehicle_frame, lay.cloud_frame, lay.sensor
    with BagWriter(path, storage) as bag:
        first = True
        for k, frame in enumerate(frames):
            stamp = int(frame.stamp_ns)
            if first and sensor is not None:
                bag.write(TF_STATIC_TOPIC, TF_MESSAGE, stamp,
                          tf_message_cdr([(vehicle_frame, cloud_frame, dataclasses.replace(sensor, stamp_ns=stamp))]))
            first = False
            if k % max(1, lay.pose_rate_div) == 0:
                pose = frame.pose
                if lay.pose_source == "odometry":
                    bag.write(lay.pose_topic, ODOMETRY, stamp, cdr.encode_odometry_cdr(pose, map_frame, vehicle_frame))
                elif lay.pose_source == "pose":
                    bag.write(lay.pose_topic, POSE_STAMPED, stamp, cdr.encode_pose_cdr(pose, map_frame))
                else:
                    bag.write(TF_TOPIC, TF_MESSAGE, stamp, tf_message_cdr([(map_frame, vehicle_frame, pose)]))
            xyz = np.asarray(frame.xyz)
            if cloud_frame == vehicle_frame:
                xyz = to_frame(xyz, frame.pose)
            elif cloud_frame != map_frame:
                xyz = to_frame(xyz, compose(frame.pose, sensor))  # type: ignore[arg-type]
            bag.write(lay.cloud_topic, POINTCLOUD2, stamp + max(1, int(round(lay.cloud_latency_s * 1e9))),
                      cdr.encode_cloud_cdr(np.asarray(xyz, dtype=np.float32), frame.roughness, stamp, cloud_frame))
        return dict(bag.counts)
