"""Porous crowns: analytic chords, Beer-Lambert pass-through, and crown points in a scan."""

import dataclasses
import math

import numpy as np
import pytest

from slopemap.core.pose import Pose
from slopemap_lab.sim.crowns import chords, crown, first_stop
from slopemap_lab.sim.lidar import CROWN, SURFACE, LidarOptions
from slopemap_lab.sim.objects import ObjectSet, raw_scan, with_objects
from slopemap_lab.sim.scenes import plane

OPTS = LidarOptions(rings=24, fov_min_deg=-25.0, fov_max_deg=25.0, azimuth_step_deg=2.0)


def _canopy_scene(density_per_m: float, slope_deg: float = 0.0):
    """A plane with one crown ahead: 4 m across, from 3 m to 7 m above the ground at (8, 0)."""
    base = plane(slope_deg, 0.0, half_extent_m=20.0)
    g = float(base.ground(np.array(8.0), np.array(0.0)))
    objects = ObjectSet(crowns=np.array([crown(8.0, 0.0, 3.0, 7.0, 2.0, density_per_m, ground_m=g)]))
    return with_objects(base, objects, name="one_crown")


def test_chords_through_a_sphere_are_twice_the_half_chord_at_their_offset():
    sphere = np.array([[10.0, 0.0, 0.0, 2.0, 2.0, 1.0]])
    offsets = np.array([0.0, 1.0, 1.9, 2.5])
    origins = np.stack([np.zeros(4), offsets, np.zeros(4)], axis=1)
    dirs = np.tile([1.0, 0.0, 0.0], (4, 1))
    enter, length = chords(origins, dirs, sphere)
    half = np.sqrt(np.maximum(4.0 - offsets**2, 0.0))
    np.testing.assert_allclose(length[:, 0], 2 * half, atol=1e-12)
    np.testing.assert_allclose(enter[:3, 0], 10.0 - half[:3], atol=1e-12)
    assert chords(origins, -dirs, sphere)[1].max() == 0.0  # a crown behind the origin is not met


@pytest.mark.parametrize("density_per_m", [0.2, 0.5, 1.0])
def test_the_fraction_of_rays_a_crown_lets_through_is_exp_of_minus_density_times_chord(density_per_m):
    n = 20_000
    sphere = np.array([[10.0, 0.0, 0.0, 1.0, 1.0, density_per_m]])
    origins, dirs = np.zeros((n, 3)), np.tile([1.0, 0.0, 0.0], (n, 1))
    stop = first_stop(origins, dirs, np.full(n, 50.0), sphere, np.random.default_rng(4))
    passed = np.isinf(stop).mean()
    assert passed == pytest.approx(math.exp(-2.0 * density_per_m), abs=0.015)
    inside = stop[np.isfinite(stop)]
    assert inside.min() >= 9.0 and inside.max() <= 11.0
    # Beer-Lambert: a stop is likelier near the entry; the mean depth of a stop is below half the chord.
    assert inside.mean() - 9.0 < 1.0


def test_a_crown_behind_the_ground_hit_stops_nothing():
    sphere = np.array([[10.0, 0.0, 0.0, 1.0, 1.0, 1e3]])
    stop = first_stop(np.zeros((5, 3)), np.tile([1.0, 0.0, 0.0], (5, 1)), np.full(5, 8.0), sphere,
                      np.random.default_rng(0))
    assert np.isinf(stop).all()


def test_crown_hits_are_above_the_ground_inside_the_crown_and_not_ground():
    scene = _canopy_scene(1.5, slope_deg=10.0)
    rs = raw_scan(scene, Pose(0, (0.0, 0.0, 0.0)), OPTS, np.random.default_rng(1))
    s = rs.scan
    in_crown = s.kind == CROWN
    assert in_crown.sum() > 30
    xyz = s.xyz.astype(np.float64)
    above = xyz[in_crown, 2] - scene.ground(xyz[in_crown, 0], xyz[in_crown, 1])
    assert above.min() > 2.5  # the crown's bottom is 3 m up (range noise aside)
    cx, cy, cz, rh, rv, _ = scene.crowns[0]
    inside = ((xyz[in_crown, 0] - cx) ** 2 + (xyz[in_crown, 1] - cy) ** 2) / rh**2 + (xyz[in_crown, 2] - cz) ** 2 / rv**2
    assert inside.max() < 1.05
    assert not rs.is_ground[in_crown].any()
    assert rs.is_ground[s.kind == SURFACE].mean() > 0.99
    assert (s.roughness[in_crown] == 1.0).all()


def test_rays_under_a_crown_reach_the_ground_beneath_it():
    scene = _canopy_scene(1e3)
    rs = raw_scan(scene, Pose(0, (0.0, 0.0, 0.0)), OPTS, np.random.default_rng(1))
    xyz = rs.scan.xyz
    beneath = rs.is_ground & (np.hypot(xyz[:, 0] - 8.0, xyz[:, 1]) < 1.8)
    assert beneath.sum() > 5  # the sensor (2 m) looks under the crown (3 m up)


def test_a_crown_of_density_zero_stops_nothing_and_a_very_dense_one_stops_every_ray_it_meets():
    pose = Pose(0, (0.0, 0.0, 0.0))
    exact = dataclasses.replace(OPTS, range_noise_m=0.0)  # the crossings draw from the rng: compare noiseless
    bare = raw_scan(plane(0.0, 0.0, half_extent_m=20.0), pose, exact)
    clear = raw_scan(_canopy_scene(0.0), pose, exact)
    assert not (clear.scan.kind == CROWN).any()
    np.testing.assert_array_equal(clear.scan.xyz, bare.scan.xyz)

    dense = raw_scan(_canopy_scene(1e3), pose, OPTS, np.random.default_rng(2)).scan
    # Every ray through the crown returns from its skin: none passes on to the ground behind it.
    crown_pts = dense.xyz[dense.kind == CROWN]
    assert len(crown_pts) > 30
    sphere = _canopy_scene(1e3).crowns
    origin = np.asarray(dense.origin)[None]
    dirs = dense.xyz_sensor / np.linalg.norm(dense.xyz_sensor, axis=1, keepdims=True)  # level sensor at yaw 0
    _, length = chords(np.repeat(origin, len(dirs), axis=0), dirs.astype(np.float64), sphere)
    through = (length[:, 0] > 0.05) & (dense.kind == SURFACE)
    assert not through.any()
    ranges = np.linalg.norm(crown_pts - origin, axis=1)
    enter, _ = chords(np.repeat(origin, len(crown_pts), axis=0),
                      ((crown_pts - origin) / ranges[:, None]).astype(np.float64), sphere)
    assert np.max(np.abs(ranges - enter[:, 0])) < 0.1  # on the skin, to the range noise


def test_bad_crowns_are_refused_naming_the_field():
    with pytest.raises(ValueError, match="crowns"):
        ObjectSet(crowns=np.zeros((1, 5)))
    with pytest.raises(ValueError, match="density"):
        ObjectSet(crowns=np.array([[0.0, 0.0, 5.0, 2.0, 2.0, -1.0]]))
    with pytest.raises(ValueError, match="bottom_m"):
        crown(0.0, 0.0, 5.0, 4.0, 2.0)
