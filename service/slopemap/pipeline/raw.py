""":class:`RawGround`: the ground of raw clouds (a source of kind ``raw``), segmented here.

What is not ground never reaches the slope map; with ``core.obstacles.enabled`` the points
standing on the ground go to the obstacle layer instead.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from slopemap.core.pose import Pose, quaternion_to_matrix
from slopemap.pipeline.counters import Counters
from slopemap.pipeline.errors import Rejected
from slopemap.pipeline.placement import CloudFrame, CloudPoints
from slopemap.pipeline.sources import CloudInput
from slopemap.segment.base import GroundSegmenter
from slopemap.segment.params import SegmentationParams


class RawGround:
    """One ground segmenter per raw source (Patchwork++ keeps state between clouds), made on its
    first cloud; per-source counts of what each cloud split into.

    Args:
        params: ``input.ground_segmentation``.
        counters: where ``points_segmented_ground``, ``points_segmented_other``,
            ``points_refined_off`` and ``points_no_return`` are counted, for each source.
        obstacles: keep the obstacle points (``core.obstacles.enabled``).
        make_segmenter: builds a segmenter (default: :func:`slopemap.segment.make_segmenter`).
    """

    def __init__(self, params: SegmentationParams, counters: Counters, *, obstacles: bool,
                 make_segmenter: Callable[[SegmentationParams], GroundSegmenter] | None = None) -> None:
        self._params = params
        self._counters = counters
        self._obstacles = obstacles
        self._make = make_segmenter
        self._segmenters: dict[str, GroundSegmenter] = {}

    def ground_of(self, source: CloudInput, frame: CloudFrame, points: CloudPoints, vehicle: Pose) -> CloudPoints:
        """The ground points of a raw cloud (in its sensor's ``frame``) and their roughness, and its
        obstacle points (non-ground, from ``obstacle_min_m`` to ``obstacle_max_m`` above the ground,
        outside ``min_range_m``) when kept.

        Segmented levelled (``gravity_aligned``): rotated by the extrinsic and the roll and pitch of
        ``vehicle`` (the pose at the cloud's stamp), so that z is up whatever the mount's tilt or the
        slope the vehicle stands on. Points at exactly (0, 0, 0) are a driver's no-returns: never
        ground, never obstacles, counted in ``points_no_return``.

        Raises:
            Rejected: ``raw_not_in_sensor_frame`` (no extrinsic: the cloud is in the map or vehicle
                frame), ``raw_no_sensor_height`` (the sensor is not above the ground and
                ``sensor_height_m`` is unset).
        """
        if frame.extrinsic is None:
            raise Rejected("raw_not_in_sensor_frame", f"raw cloud frame_id {frame.name!r} is the map or vehicle "
                                                      "frame: a raw cloud must be in its sensor's frame, with an "
                                                      "extrinsic")
        params = self._params
        xyz = np.asarray(points.xyz_m, np.float32)
        level = levelling(frame.extrinsic, vehicle) if params.gravity_aligned else None
        mounted_m = float(frame.extrinsic.position[2]) if level is None else float(level[1])
        height_m = params.sensor_height_m if params.sensor_height_m is not None else mounted_m
        if not height_m > 0:
            raise Rejected("raw_no_sensor_height", f"the sensor of {source.name} is {height_m:g} m above the vehicle "
                                                   "frame; set input.ground_segmentation.sensor_height_m")
        # numba loads with the first raw cloud, not with the configuration that names this package.
        from slopemap.compiled import points as compiled_points

        # (0, 0, 0), -0 too; NaN rows are not and stay non-finite. Into a new array: the decoded
        # rows stay the points the map and the obstacles get.
        seen = np.empty((len(xyz), 3), np.float32) if level is None else xyz @ level[0].T
        no_returns = compiled_points.nan_no_returns(xyz, seen, level is None)
        if no_returns:
            self._counters.add("points_no_return", no_returns, source=source.name)
        seg = self._segmenter(source.name).segment(np.ascontiguousarray(seen, np.float32), height_m)
        self._counters.add("points_segmented_ground", int(seg.ground.sum()), source=source.name)
        self._counters.add("points_segmented_other", int((~seg.ground).sum()), source=source.name)
        self._counters.add("points_refined_off", seg.refined_off, source=source.name)
        obstacles = None
        if self._obstacles:
            near = np.square(seen[:, :2]).sum(axis=1) < np.float32(params.min_range_m) ** 2  # the vehicle itself
            keep = seg.obstacles(params.obstacle_min_m, params.obstacle_max_m) & ~near
            obstacles = compiled_points.rows_where(keep, xyz)
        roughness = None if points.roughness is None else points.roughness[seg.ground]
        # A compiled row gather: numpy's of the decoded message's strided rows is several times slower.
        return CloudPoints(compiled_points.rows_where(seg.ground, xyz), roughness, obstacles)

    def _segmenter(self, name: str) -> GroundSegmenter:
        segmenter = self._segmenters.get(name)
        if segmenter is None:
            make = self._make
            if make is None:
                from slopemap.segment import make_segmenter as make  # Patchwork++ only where raw clouds are configured
            segmenter = self._segmenters[name] = make(self._params)
        return segmenter


def levelling(extrinsic: Pose, vehicle: Pose) -> tuple[np.ndarray, float]:
    """The rotation (float32 ``(3, 3)``) that takes sensor-frame points to a frame with the sensor's
    origin whose z is up (the map's), and the sensor's height above the vehicle frame's origin
    along that z, m: the extrinsic, then the vehicle's roll and pitch, its heading left out."""
    r_vehicle = quaternion_to_matrix(vehicle.orientation)
    yaw = np.arctan2(r_vehicle[1, 0], r_vehicle[0, 0])
    c, s = np.cos(yaw), np.sin(yaw)
    unyaw = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    tilt = unyaw @ r_vehicle  # roll and pitch alone
    rotation = tilt @ quaternion_to_matrix(extrinsic.orientation)
    height_m = float((tilt @ np.asarray(extrinsic.position, np.float64))[2])
    return rotation.astype(np.float32), height_m
