"""``slopemap demo --bag``: one scene's simulated drive as a rosbag2 bag, to try ``slopemap replay`` on.

The bag looks like a real vehicle's: sensor_msgs/PointCloud2 ground clouds (with roughness) in
the LiDAR's own frame on ``/points_ground``, nav_msgs/Odometry poses on ``/odom`` and the
LiDAR's mounting on ``/tf_static`` (:func:`slopemap_lab.sim.bag.write_drive_bag`), so replay has to
place each cloud through the static transform and the pose at its stamp, as it would for a real
drive. The frames (``odom``, ``base_link``) are the configuration's defaults: ``slopemap replay
BAG`` needs no option. A raw scene's bag holds every return, organized as an Ouster driver sends
it, on ``/lidar/points``; the demo writes the configuration that segments it beside the bag.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from slopemap_lab.demo.scene_run import frame_count
from slopemap_lab.sim.bag import BagLayout, sensor_bag_layout, write_drive_bag, write_sensor_bag
from slopemap_lab.sim.drive import Drive
from slopemap_lab.sim.organized import organized_frames

#: The cloud's frame, its pose in ``base_link`` written once to /tf_static.
SENSOR_FRAME = "lidar"
#: Stamp of the drive's start: fixed, so the same options write the same bag (2024-01-01T00:00:00Z).
START_NS = 1_704_067_200 * 1_000_000_000


def write_scene_bag(path: str | Path, vehicle: Drive, *, seconds: float | None = None, storage: str = "mcap",
                    progress: Any = None, label: str = "", raw: bool = False) -> dict[str, int]:
    """Drive ``vehicle`` along its scene's path (at most ``seconds`` simulated s; default the whole
    path) and write it to the bag ``path`` (which must not exist: :class:`slopemap.bag.BagError`).

    The drive starts at :data:`START_NS` whatever ``vehicle.start_ns`` says. ``progress``
    (optional) is told ``start(label, clouds)`` (``label`` defaults to the scene's name),
    ``update(done)``, ``finish()`` and, on an exception, ``abort()``: the ray-cast is the slow
    part. ``raw``: the scans as a driver sends them (every return, organized, per-point times) on
    ``/lidar/points``, for a raw cloud source. Returns the message count per topic.
    """
    whole_s = vehicle.duration_s
    seconds = whole_s if seconds is None else min(seconds, whole_s)
    # The LiDAR sits where the simulation casts from: its extrinsic in the base frame.
    sensor = dataclasses.replace(vehicle.lidar.extrinsic, stamp_ns=START_NS)
    moved = dataclasses.replace(vehicle, start_ns=START_NS)
    if raw:
        frames = organized_frames(moved, seconds, no_return="zero")
        layout = sensor_bag_layout(sensor, "ouster", cloud_frame=SENSOR_FRAME, cloud_topic="/lidar/points")

        def write(items: Any) -> dict[str, int]:
            return write_sensor_bag(path, items, layout, "ouster", storage=storage)
    else:
        frames = moved.frames(seconds)
        layout = BagLayout(pose_source="odometry", cloud_frame=SENSOR_FRAME, sensor=sensor)

        def write(items: Any) -> dict[str, int]:
            return write_drive_bag(path, items, layout, storage=storage)
    if progress is None:
        return write(frames)

    def counted(items: Any) -> Any:
        for k, item in enumerate(items):
            yield item
            progress.update(k + 1)

    progress.start(label or vehicle.scene.name, frame_count(seconds, vehicle.lidar_rate_hz))
    try:
        counts = write(counted(frames))
    except BaseException:
        progress.abort()
        raise
    progress.finish(f"{seconds:.1f} s of simulated drive")
    return counts
