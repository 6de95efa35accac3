"""A bag of a simulated drive, to try ``slopemap replay`` (and test it) without a vehicle.

:func:`write_drive_bag` writes ground clouds (x, y, z, roughness) as the service's own format;
:func:`write_sensor_bag` writes whole raw scans as a real driver publishes them
(:mod:`slopemap_lab.sim.drivers`: Ouster, Velodyne, Hesai layouts), in the sensor frame, with the
sensor's extrinsic on /tf_static.
"""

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
from slopemap.wire import cdr
from slopemap_lab.sim.drivers import DriverLayout, encode_driver_cloud_cdr, get_layout
from slopemap_lab.sim.lidar import to_frame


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
    cloud_frame, sensor = lay.cloud_frame, lay.sensor
    with BagWriter(path, storage) as bag:
        for k, frame in enumerate(frames):
            stamp = int(frame.stamp_ns)
            _write_pose(bag, lay, k, frame)
            xyz = np.asarray(frame.xyz)
            if cloud_frame == lay.vehicle_frame:
                xyz = to_frame(xyz, frame.pose)
            elif cloud_frame != lay.map_frame:
                xyz = to_frame(xyz, compose(frame.pose, sensor))  # type: ignore[arg-type]
            bag.write(lay.cloud_topic, POINTCLOUD2, stamp + max(1, int(round(lay.cloud_latency_s * 1e9))),
                      cdr.encode_cloud_cdr(np.asarray(xyz, dtype=np.float32), frame.roughness, stamp, cloud_frame))
        return dict(bag.counts)


def sensor_bag_layout(extrinsic: Pose, driver: str | DriverLayout = "ouster", **changes: Any) -> BagLayout:
    """A :class:`BagLayout` for :func:`write_sensor_bag`: the driver's frame and topic, the sensor at
    ``extrinsic`` (its pose in the vehicle frame, e.g. ``LidarOptions.extrinsic``), Odometry poses;
    ``changes`` override any field."""
    lay = get_layout(driver)
    fields = {"pose_source": "odometry", "cloud_frame": lay.frame_id, "sensor": extrinsic,
              "cloud_topic": lay.topic, "cloud_latency_s": 0.1}
    fields.update(changes)
    return BagLayout(**fields)


def write_sensor_bag(path: str | Path, frames: Iterable[Any], layout: BagLayout, driver: str | DriverLayout = "ouster",
                     *, storage: str = "mcap") -> dict[str, int]:
    """Write raw scans as a real driver and robot would log them.

    Args:
        frames: :class:`~slopemap_lab.sim.organized.OrganizedFrame` (``stamp_ns``, reported ``pose``,
            ``cloud``), e.g. :func:`~slopemap_lab.sim.organized.organized_frames` of a drive.
        layout: topics, frames and poses; its ``cloud_frame`` must be a sensor frame with ``sensor``
            set (:func:`sensor_bag_layout`): the extrinsic goes once to /tf_static.
        driver: the PointCloud2 layout (:data:`slopemap_lab.sim.drivers.LAYOUTS`).
        storage: ``"mcap"`` or ``"sqlite3"``.

    Each frame's pose is logged at its stamp, its cloud ``layout.cloud_latency_s`` later (a driver
    publishes a sweep when it ends). Returns the message count per topic.
    """
    if layout.sensor is None or layout.cloud_frame in (layout.map_frame, layout.vehicle_frame):
        raise ValueError(f"layout must put clouds in a sensor frame with its sensor= pose, got cloud_frame "
                         f"{layout.cloud_frame!r}")
    lay = get_layout(driver)
    with BagWriter(path, storage) as bag:
        for k, frame in enumerate(frames):
            stamp = int(frame.stamp_ns)
            _write_pose(bag, layout, k, frame)
            bag.write(layout.cloud_topic, POINTCLOUD2, stamp + max(1, int(round(layout.cloud_latency_s * 1e9))),
                      encode_driver_cloud_cdr(frame.cloud, lay, layout.cloud_frame))
        return dict(bag.counts)


def _write_pose(bag: BagWriter, lay: BagLayout, k: int, frame: Any) -> None:
    """The sensor's extrinsic before the first frame, then the frame's pose (every ``pose_rate_div``-th)."""
    stamp = int(frame.stamp_ns)
    if k == 0 and lay.sensor is not None:
        bag.write(TF_STATIC_TOPIC, TF_MESSAGE, stamp,
                  tf_message_cdr([(lay.vehicle_frame, lay.cloud_frame, dataclasses.replace(lay.sensor, stamp_ns=stamp))]))
    if k % max(1, lay.pose_rate_div) == 0:
        pose = frame.pose
        if lay.pose_source == "odometry":
            bag.write(lay.pose_topic, ODOMETRY, stamp, cdr.encode_odometry_cdr(pose, lay.map_frame, lay.vehicle_frame))
        elif lay.pose_source == "pose":
            bag.write(lay.pose_topic, POSE_STAMPED, stamp, cdr.encode_pose_cdr(pose, lay.map_frame))
        else:
            bag.write(TF_TOPIC, TF_MESSAGE, stamp, tf_message_cdr([(lay.map_frame, lay.vehicle_frame, pose)]))
