""":class:`RawGround`: the ground of raw clouds (a source of kind ``raw``), segmented here.

What is not ground never reaches the slope map; with ``core.obstacles.enabled`` the points
standing on the ground go to the obstacle layer instead.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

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
        counters: where ``points_segmented_ground``, ``points_segmented_other`` and
            ``points_refined_off`` are counted, for each source.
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

    def ground_of(self, source: CloudInput, frame: CloudFrame, points: CloudPoints) -> CloudPoints:
        """The ground points of a raw cloud (in its sensor's ``frame``) and their roughness, and its
        obstacle points (non-ground, at least ``obstacle_min_m`` above the ground) when kept.

        Raises:
            Rejected: ``raw_not_in_sensor_frame`` (no extrinsic: the cloud is in the map or vehicle
                frame), ``raw_no_sensor_height`` (the sensor is not above the vehicle frame and
                ``sensor_height_m`` is unset).
        """
        if frame.extrinsic is None:
            raise Rejected("raw_not_in_sensor_frame", f"raw cloud frame_id {frame.name!r} is the map or vehicle "
                                                      "frame: a raw cloud must be in its sensor's frame, with an "
                                                      "extrinsic")
        params = self._params
        height_m = params.sensor_height_m if params.sensor_height_m is not None else float(frame.extrinsic.position[2])
        if not height_m > 0:
            raise Rejected("raw_no_sensor_height", f"the sensor of {source.name} is {height_m:g} m above the vehicle "
                                                   "frame; set input.ground_segmentation.sensor_height_m")
        xyz = points.xyz_m
        seg = self._segmenter(source.name).segment(np.asarray(xyz, np.float32), height_m)
        self._counters.add("points_segmented_ground", int(seg.ground.sum()), source=source.name)
        self._counters.add("points_segmented_other", int((~seg.ground).sum()), source=source.name)
        self._counters.add("points_refined_off", seg.refined_off, source=source.name)
        # np.compress: a row gather several times faster than boolean indexing of an (N, 3) array
        obstacles = np.compress(seg.obstacles(params.obstacle_min_m), xyz, axis=0) if self._obstacles else None
        roughness = None if points.roughness is None else points.roughness[seg.ground]
        return CloudPoints(np.compress(seg.ground, xyz, axis=0), roughness, obstacles)

    def _segmenter(self, name: str) -> GroundSegmenter:
        segmenter = self._segmenters.get(name)
        if segmenter is None:
            make = self._make
            if make is None:
                from slopemap.segment import make_segmenter as make  # Patchwork++ only where raw clouds are configured
            segmenter = self._segmenters[name] = make(self._params)
        return segmenter
