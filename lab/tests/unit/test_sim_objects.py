"""Objects in the simulator: where they stand, the raw scan's truth labels, and the truth ground."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slopemap.core.pose import Pose
from slopemap_lab.sim.drive import Drive
from slopemap_lab.sim.lidar import LidarOptions, scan
from slopemap_lab.sim.objects import (OBJECT_SCENES, ObjectScene, ObjectSet, get_object_scene, pole, raw_frames,
                                  raw_scan, trunk, vehicle, wall, with_objects)
from slopemap_lab.sim.scenes import berms, plane, street

SMALL = LidarOptions(rings=32, azimuth_step_deg=1.0)


def _yard() -> ObjectScene:
    """A 5 deg plane with a car 8 m ahead, a pole to the left and a wall behind, 20 m square."""
    objects = ObjectSet(boxes=np.array([vehicle(8.0, 0.0), wall(-8.0, 0.0, 90.0)]),
                        cylinders=np.array([pole(0.0, 6.0)]))
    return with_objects(plane(5.0, 0.0, half_extent_m=20.0), objects, name="yard")


def test_objects_stand_where_they_say_with_their_sizes():
    objects = ObjectSet(boxes=np.array([vehicle(10.0, -3.0, 90.0)]), cylinders=np.array([trunk(0.0, 5.0)]))
    x = np.array([10.0, 10.0, 10.0, 11.0, 0.0, 0.15, 0.3, 30.0])
    y = np.array([-3.0, -1.0, -0.5, -3.0, 5.0, 5.0, 5.0, 30.0])
    # Yawed 90 deg, the car's 4.5 m run along y: (10, -1) is on it, (10, -0.5) and (11, -3) are off.
    np.testing.assert_allclose(objects.height(x, y), [1.5, 1.5, 0.0, 0.0, 3.0, 3.0, 0.0, 0.0])
    grid = objects.height(np.linspace(-5, 15, 7)[None, :], np.linspace(-5, 8, 4)[:, None])
    assert grid.shape == (4, 7)
    assert len(objects) == 2 and len(ObjectSet()) == 0


def test_the_object_scene_surface_stands_objects_on_the_ground_and_keeps_the_truth_ground():
    scene = _yard()
    base = plane(5.0, 0.0, half_extent_m=20.0)
    x, y = np.array([8.0, 3.0, 0.0, -8.0]), np.array([0.0, 0.0, 6.0, 4.0])
    g = base.ground(x, y)
    np.testing.assert_allclose(scene.surface(x, y), g + np.array([1.5, 0.0, 4.0, 2.0]))
    np.testing.assert_allclose(scene.ground(x, y), g)
    t_obj, t_base = scene.truth(-30, -30, (60, 60), 0.3), base.truth(-30, -30, (60, 60), 0.3)
    for key in t_base:
        np.testing.assert_array_equal(t_obj[key], t_base[key])
    foot = scene.object_footprint(-30, -30, (60, 60), 0.3)
    assert foot.dtype == bool and 70 < foot.sum() < 140  # a car (~90 cells), a wall (~34), a pole


def test_registered_scenes_keep_their_ground_truth_and_their_path_clear_of_objects():
    for name, base in (("street_objects", street()), ("berms_trees", berms())):
        scene = get_object_scene(name)
        assert isinstance(scene, ObjectScene) and scene.name == name and len(scene.objects) > 0
        assert scene.path == base.path
        t_obj, t_base = scene.truth(-80, -80, (160, 160), 0.3), base.truth(-80, -80, (160, 160), 0.3)
        np.testing.assert_array_equal(t_obj["slope"], t_base["slope"])
        np.testing.assert_array_equal(t_obj["height"], t_base["height"])
        # Nothing within 1.5 m of the path: the drive never runs into an object.
        pts = np.asarray(scene.path)
        s = np.linspace(0.0, 1.0, 400)[:, None]
        along = (pts[:-1, None] * (1 - s[None]) + pts[1:, None] * s[None]).reshape(-1, 2)
        ang = np.linspace(0, 2 * math.pi, 16, endpoint=False)
        ring = along[:, None, :] + 1.5 * np.stack([np.cos(ang), np.sin(ang)], axis=-1)[None]
        assert scene.objects.height(ring[..., 0], ring[..., 1]).max() == 0.0, name
    assert set(OBJECT_SCENES) == {"street_objects", "berms_trees", "forest"}
    with pytest.raises(ValueError, match="street_objects"):
        get_object_scene("nope")


def test_a_raw_scan_labels_object_points_and_ground_points_correctly():
    scene = _yard()
    rs = raw_scan(scene, Pose(0, (0.0, 0.0, 0.0)), SMALL, np.random.default_rng(1))
    xyz = rs.scan.xyz.astype(np.float64)
    lab = rs.is_ground
    assert lab.dtype == bool and lab.shape == (len(xyz),)
    above = xyz[:, 2] - scene.ground(xyz[:, 0], xyz[:, 1])
    near = scene.objects.height(xyz[:, 0], xyz[:, 1]) > 0
    # Objects: hundreds of points, each clear of the ground and on (or at the side of) an object.
    obj = xyz[~lab]
    assert (~lab).sum() > 300
    assert np.all(above[~lab] > 0.1)
    dist_car = np.maximum(np.abs(obj[:, 0] - 8.0) - 2.25, np.abs(obj[:, 1]) - 0.9)
    dist_wall = np.maximum(np.abs(obj[:, 0] + 8.0) - 0.15, np.abs(obj[:, 1]) - 5.0)
    dist_pole = np.hypot(obj[:, 0], obj[:, 1] - 6.0) - 0.1
    assert np.all(np.minimum(np.minimum(dist_car, dist_wall), dist_pole) < 0.25)
    assert (~lab & near).sum() > 0.6 * (~lab).sum()
    # Ground: on the plane within the range noise, none on an object's top.
    assert np.all(np.abs(above[lab]) < 0.1)
    # The 2 m wall hides the ground just behind it from a 2 m sensor's downward rings.
    behind = lab & (xyz[:, 0] < -8.3) & (xyz[:, 0] > -12.0) & (np.abs(xyz[:, 1]) < 4.0)
    assert behind.sum() == 0


def test_a_scene_without_objects_scans_as_before_and_is_all_ground():
    base = plane(5.0, 0.0, half_extent_m=20.0)
    pose = Pose(0, (0.0, 0.0, 0.0))
    plain = scan(base, pose, SMALL, np.random.default_rng(2))
    empty = raw_scan(with_objects(base, ObjectSet()), pose, SMALL, np.random.default_rng(2))
    np.testing.assert_array_equal(empty.scan.xyz, plain.xyz)
    np.testing.assert_array_equal(empty.scan.roughness, plain.roughness)
    assert empty.is_ground.all()
    assert raw_scan(base, pose, SMALL, np.random.default_rng(2)).is_ground.all()


def test_raw_frames_label_every_point_of_a_drive():
    drive = Drive(_yard(), speed_mps=2.0, lidar=LidarOptions(rings=16, azimuth_step_deg=2.0), lidar_rate_hz=5.0)
    frames = list(raw_frames(drive, seconds=0.4))
    assert len(frames) == 3
    for f in frames:
        assert f.is_ground.shape == (len(f.xyz),) and f.roughness.shape == (len(f.xyz),)
        assert f.true_pose == drive.true_pose(f.stamp_ns)
    assert any((~f.is_ground).any() for f in frames)


@pytest.mark.parametrize("kwargs, field", [
    ({"boxes": np.zeros((1, 5))}, "boxes"), ({"cylinders": np.array([[0.0, 0.0, -0.1, 1.0]])}, "cylinders"),
    ({"boxes": np.array([[0.0, 0.0, 1.0, 1.0, np.nan, 0.0]])}, "boxes"),
])
def test_bad_objects_are_refused_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        ObjectSet(**kwargs)


def test_a_pole_thinner_than_a_cell_touches_cells_whose_centres_it_misses():
    from slopemap_lab.sim.objects import ObjectSet, pole, with_objects
    from slopemap_lab.sim.scenes import street

    scene = with_objects(street(), ObjectSet(cylinders=np.array([pole(0.0, 0.0)])))  # 0.2 m on a cell corner
    centres = scene.object_footprint(-10, -10, (20, 20), 0.3)
    touching = scene.object_footprint(-10, -10, (20, 20), 0.3, touching=True)
    assert not centres.any()
    assert touching.sum() == 4 and touching[9:11, 9:11].all()


def test_the_forest_floor_slopes_5_to_20_deg_everywhere_and_varies_over_that_range():
    scene = get_object_scene("forest")
    slope = np.degrees(scene.truth(-133, -133, (266, 266), 0.3)["slope"])  # the whole 80 m square
    assert slope.min() >= 5.0 and slope.max() <= 20.0
    assert slope.min() < 7.0 and slope.max() > 18.0


def test_the_forest_has_crowns_3_to_15_m_up_over_trunks_and_a_clear_track_of_about_50_m():
    scene = get_object_scene("forest")
    assert 40.0 <= Drive(scene).path_length_m <= 60.0
    crowns = scene.crowns
    g = scene.ground(crowns[:, 0], crowns[:, 1])
    bottom, top = crowns[:, 2] - crowns[:, 4] - g, crowns[:, 2] + crowns[:, 4] - g
    trees, bushes = bottom >= 2.0, bottom < 2.0
    assert trees.sum() >= 100 and bushes.sum() >= 20
    assert bottom[trees].min() >= 3.0 and top[trees].max() <= 15.0 + 1e-9 and top[bushes].max() < 1.6
    cyl = scene.objects.cylinders
    assert len(cyl) == trees.sum() and 0.2 <= 2 * cyl[:, 2].min() and 2 * cyl[:, 2].max() <= 0.5
    np.testing.assert_allclose(cyl[:, :2], crowns[trees, :2])  # each trunk under its crown
    # Nothing on the ground within 1.5 m of the track: trunks and bushes stand off it.
    pts = np.asarray(scene.path)
    s = np.linspace(0.0, 1.0, 400)[:, None]
    along = (pts[:-1, None] * (1 - s[None]) + pts[1:, None] * s[None]).reshape(-1, 2)
    d = np.hypot(along[:, None, 0] - crowns[None, bushes, 0], along[:, None, 1] - crowns[None, bushes, 1])
    assert (d - crowns[None, bushes, 3]).min() >= 1.5
    ang = np.linspace(0, 2 * math.pi, 16, endpoint=False)
    ring = along[:, None, :] + 1.5 * np.stack([np.cos(ang), np.sin(ang)], axis=-1)[None]
    assert scene.objects.height(ring[..., 0], ring[..., 1]).max() == 0.0


def test_the_forest_is_reproducible_from_its_seed():
    from slopemap_lab.sim.objects import forest

    a, b, c = forest(), forest(), forest(12)
    np.testing.assert_array_equal(a.crowns, b.crowns)
    x, y = np.linspace(-30, 30, 50), np.linspace(-20, 25, 50)
    np.testing.assert_array_equal(a.ground(x, y), b.ground(x, y))
    assert a.crowns.shape != c.crowns.shape or not np.array_equal(a.crowns, c.crowns)


def test_a_forest_scan_holds_ground_trunks_and_crowns_each_labelled():
    from slopemap_lab.sim.lidar import CROWN, SURFACE

    scene = get_object_scene("forest")
    drive = Drive(scene)
    opts = LidarOptions(rings=32, fov_min_deg=-25.0, fov_max_deg=25.0, azimuth_step_deg=2.0)
    rs = raw_scan(scene, drive.true_pose(int(4e9)), opts, np.random.default_rng(0))
    xyz, kind = rs.scan.xyz.astype(np.float64), rs.scan.kind
    above = xyz[:, 2] - scene.ground(xyz[:, 0], xyz[:, 1])
    assert rs.is_ground.sum() > 300 and (kind == CROWN).sum() > 100
    trunk_pts = (kind == SURFACE) & ~rs.is_ground
    assert trunk_pts.sum() > 20
    assert np.all(above[rs.is_ground] < 0.5)  # the floor with undergrowth (0.4 m at most) leaked by half
    assert not rs.is_ground[kind == CROWN].any()


def test_wild_points_come_in_the_requested_fraction_of_a_drives_clouds_and_are_not_ground():
    from slopemap_lab.sim.lidar import WILD

    opts = LidarOptions(rings=8, azimuth_step_deg=6.0, wild_cloud_fraction=0.25, wild_points_per_cloud=3)
    drive = Drive(_yard(), speed_mps=2.0, lidar=opts, lidar_rate_hz=10.0)
    frames = list(raw_frames(drive, seconds=1.5))
    wild = [int((f.kind == WILD).sum()) for f in frames]
    assert len(frames) == 16 and sum(w > 0 for w in wild) == 4  # exactly a quarter
    assert set(wild) == {0, 3}
    assert not any(f.is_ground[f.kind == WILD].any() for f in frames)
    assert all(f.is_ground[f.kind != WILD].any() for f in frames)


def test_a_sweeping_drives_raw_frames_carry_times_and_place_each_point_from_its_own_pose():
    from slopemap_lab.sim.lidar import points_to_map

    opts = LidarOptions(rings=8, azimuth_step_deg=6.0, sweep_s=0.1, range_noise_m=0.0, mount_pitch_deg=15.0)
    drive = Drive(_yard(), speed_mps=3.0, lidar=opts, lidar_rate_hz=10.0)
    f = list(raw_frames(drive, seconds=0.2))[-1]
    assert f.time_offset_ns.shape == (len(f.xyz),) and f.xyz_sensor.shape == f.xyz.shape
    assert 0 <= f.time_offset_ns.min() and f.time_offset_ns.max() < 1e8
    own = points_to_map(f.xyz_sensor, f.time_offset_ns, f.stamp_ns, drive.true_pose, opts.extrinsic)
    np.testing.assert_allclose(own, f.xyz, atol=2e-3)
    assert f.ring.dtype == np.uint16 and f.intensity.dtype == np.float32


def test_object_heights_are_the_same_on_a_lattice_scattered_or_object_by_object():
    from slopemap_lab.sim.objects import _cylinder_height

    objects = get_object_scene("forest").objects
    rng = np.random.default_rng(1)
    near = np.repeat(objects.cylinders[:, :2], 40, axis=0) + rng.normal(0.0, 0.2, (40 * len(objects.cylinders), 2))
    x, y = near[:, 0], near[:, 1]
    one_by_one = np.zeros(len(x))
    for row in objects.cylinders:
        one_by_one = np.maximum(one_by_one, _cylinder_height(row, x, y))
    assert (one_by_one > 0).mean() > 0.3  # many on a trunk, the rest beside it
    np.testing.assert_array_equal(objects.height(x, y), one_by_one)  # the bucketed path
    xs, ys = np.linspace(-20, 20, 161), np.linspace(-10, 10, 81)
    gx, gy = np.meshgrid(xs, ys)
    np.testing.assert_array_equal(objects.height(xs[None, :], ys[:, None]), objects.height(gx, gy))
