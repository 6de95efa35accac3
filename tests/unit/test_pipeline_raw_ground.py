"""The ground of raw clouds, with a hand-made segmentation in place of Patchwork++: what is kept, what
is counted, and when a raw cloud is refused."""

from __future__ import annotations

import numpy as np
import pytest

from slopemap.core.pose import Pose
from slopemap.pipeline.counters import Counters
from slopemap.pipeline.errors import Rejected
from slopemap.pipeline.placement import CloudFrame, CloudPoints
from slopemap.pipeline.raw import RawGround
from slopemap.pipeline.sources import CloudInput
from slopemap.segment import Segmentation, SegmentationParams

SOURCE = CloudInput("front", "robot/front", kind="raw")
SENSOR = CloudFrame("lidar", Pose(0, (0.0, 0.0, 1.8)), "sensor")
#: four points: two ground, one 1 m above it, one 0.1 m above it
XYZ = np.array([[5.0, 0.0, -1.8], [6.0, 0.0, -1.8], [7.0, 0.0, -0.8], [8.0, 0.0, -1.7]], np.float32)
ROUGHNESS = np.array([0.1, 0.2, 0.3, 0.4], np.float32)


class FakeSegmenter:
    """Calls the first two points ground, the last two 1 m and 0.1 m above it; remembers its calls."""

    def __init__(self) -> None:
        self.calls: list[tuple[np.ndarray, float]] = []

    def segment(self, xyz_sensor: np.ndarray, sensor_height_m: float) -> Segmentation:
        self.calls.append((xyz_sensor, sensor_height_m))
        height = np.array([0.0, 0.0, 1.0, 0.1], np.float32)
        return Segmentation(np.array([True, True, False, False]), height, "fake", refined_off=1)


def _raw(obstacles: bool = False, **params) -> tuple[RawGround, Counters, list[FakeSegmenter]]:
    made: list[FakeSegmenter] = []

    def make(_params: SegmentationParams) -> FakeSegmenter:
        made.append(FakeSegmenter())
        return made[-1]

    counters = Counters()
    return RawGround(SegmentationParams(**params), counters, obstacles=obstacles, make_segmenter=make), counters, made


def test_only_the_ground_points_and_their_roughness_are_kept():
    raw, _, _ = _raw()
    ground = raw.ground_of(SOURCE, SENSOR, CloudPoints(XYZ, ROUGHNESS))
    np.testing.assert_array_equal(ground.xyz_m, XYZ[:2])
    np.testing.assert_array_equal(ground.roughness, ROUGHNESS[:2])
    assert ground.obstacle_xyz_m is None


def test_what_each_cloud_split_into_is_counted_for_its_source():
    raw, counters, _ = _raw()
    raw.ground_of(SOURCE, SENSOR, CloudPoints(XYZ))
    assert counters.by_source()["front"] == {"points_segmented_ground": 2, "points_segmented_other": 2,
                                             "points_refined_off": 1}


def test_with_obstacles_kept_the_points_standing_high_enough_above_the_ground_are_obstacles():
    raw, _, _ = _raw(obstacles=True, obstacle_min_m=0.3)
    ground = raw.ground_of(SOURCE, SENSOR, CloudPoints(XYZ))
    np.testing.assert_array_equal(ground.obstacle_xyz_m, XYZ[2:3])


def test_the_segmenter_is_given_float32_points_and_the_extrinsics_height():
    raw, _, made = _raw()
    raw.ground_of(SOURCE, SENSOR, CloudPoints(XYZ.astype(np.float64)))
    xyz, height_m = made[0].calls[0]
    assert xyz.dtype == np.float32 and height_m == 1.8


def test_a_configured_sensor_height_overrides_the_extrinsics():
    raw, _, made = _raw(sensor_height_m=2.5)
    raw.ground_of(SOURCE, SENSOR, CloudPoints(XYZ))
    assert made[0].calls[0][1] == 2.5


def test_each_source_gets_a_segmenter_of_its_own_made_once():
    raw, _, made = _raw()
    other = CloudInput("rear", "robot/rear", kind="raw")
    for source in (SOURCE, other, SOURCE):
        raw.ground_of(source, SENSOR, CloudPoints(XYZ))
    assert [len(m.calls) for m in made] == [2, 1]


def test_a_raw_cloud_without_an_extrinsic_is_refused_as_not_in_its_sensors_frame():
    raw, counters, made = _raw()
    with pytest.raises(Rejected, match="raw cloud frame_id 'base_link' is the map or vehicle frame") as info:
        raw.ground_of(SOURCE, CloudFrame("base_link", None, "vehicle"), CloudPoints(XYZ))
    assert info.value.reason == "raw_not_in_sensor_frame" and not made and not counters.by_source()


def test_a_sensor_not_above_the_vehicle_frame_is_refused_for_want_of_a_height():
    raw, _, made = _raw()
    level = CloudFrame("lidar", Pose(0, (1.0, 0.0, 0.0)), "sensor")
    with pytest.raises(Rejected, match="the sensor of front is 0 m above the vehicle frame") as info:
        raw.ground_of(SOURCE, level, CloudPoints(XYZ))
    assert info.value.reason == "raw_no_sensor_height" and not made
