"""Simulation for tests, benchmarks and the demo: terrain scenes with ground truth, a spinning
multi-ring LiDAR ray-cast over them, a vehicle driving a scene's path, and map metrics.

numpy (and OpenCV for morphology) only; nothing here is needed to run the service.
``slopemap_lab.sim.drive.drive(scene, ...)`` is the one-call way to get frames.
"""

from slopemap_lab.sim.drive import Drive, Frame, PoseNoise
from slopemap_lab.sim.lidar import LidarOptions, Scan, scan, sensor_pose, to_frame
from slopemap_lab.sim.scenes import SCENES, Scene, get_scene, plane

__all__ = [
    "SCENES",
    "Drive",
    "Frame",
    "LidarOptions",
    "PoseNoise",
    "Scan",
    "Scene",
    "get_scene",
    "plane",
    "scan",
    "sensor_pose",
    "to_frame",
]
