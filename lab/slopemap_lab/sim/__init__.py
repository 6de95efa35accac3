"""Simulation for tests, benchmarks and the demo: terrain scenes with ground truth, a spinning
multi-ring LiDAR ray-cast over them, a vehicle driving a scene's path, and map metrics.

numpy (and OpenCV for morphology) only; nothing here is needed to run the service.
``slopemap_lab.sim.drive.drive(scene, ...)`` is the one-call way to get frames. What real scans
have is here too: porous crowns that overhang (:mod:`~slopemap_lab.sim.crowns`, the ``forest``
scene of :mod:`~slopemap_lab.sim.objects`), a tilted mount, a sweep that takes time, wild points,
organized clouds (:mod:`~slopemap_lab.sim.organized`) and real drivers' PointCloud2 layouts
(:mod:`~slopemap_lab.sim.drivers`, :func:`~slopemap_lab.sim.bag.write_sensor_bag`).
"""

from slopemap_lab.sim.drive import Drive, Frame, PoseNoise
from slopemap_lab.sim.lidar import CROWN, SURFACE, WILD, LidarOptions, Scan, points_to_map, scan, sensor_pose, to_frame
from slopemap_lab.sim.scenes import SCENES, Scene, get_scene, plane

__all__ = [
    "CROWN",
    "SCENES",
    "SURFACE",
    "WILD",
    "Drive",
    "Frame",
    "LidarOptions",
    "PoseNoise",
    "Scan",
    "Scene",
    "get_scene",
    "plane",
    "points_to_map",
    "scan",
    "sensor_pose",
    "to_frame",
]
