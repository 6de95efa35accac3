"""Scenes: the truth is the analytic ground, and the registry's scenes are sound test beds."""

import math

import numpy as np
import pytest

from slopemap_lab.sim.scenes import SCENES, Scene, get_scene, plane, ramp, smoothstep


@pytest.mark.parametrize("slope_deg, azimuth_deg", [(10.0, 0.0), (25.0, 135.0), (5.0, -90.0), (30.0, 180.0)])
def test_plane_truth_is_the_analytic_slope_and_azimuth(slope_deg, azimuth_deg):
    scene = plane(slope_deg, azimuth_deg)
    t = scene.truth(-20, 7, (12, 15), 0.3, lethal_slope_deg=16.7)
    assert t["slope"].dtype == np.float32 and t["slope"].shape == (12, 15)
    np.testing.assert_allclose(np.degrees(t["slope"]), slope_deg, atol=1e-3)
    err = (t["slope_dir"] - math.radians(azimuth_deg) + np.pi) % (2 * np.pi) - np.pi
    np.testing.assert_allclose(err, 0.0, atol=1e-5)
    assert t["lethal"].dtype == np.uint8
    assert np.all(t["lethal"] == (1 if slope_deg > 16.7 else 0))
    assert not t["vegetation"].any()


def test_truth_lattice_uses_cell_centres_and_rows_as_y():
    scene = plane(10.0, 90.0)  # rises towards +y
    t = scene.truth(3, -4, (5, 6), 0.5)
    g = math.tan(math.radians(10.0))
    expected_row0 = g * (-4 + 0.5) * 0.5
    np.testing.assert_allclose(t["height"][0], expected_row0, atol=1e-6)
    assert np.all(np.diff(t["height"], axis=0) > 0)  # row 0 is the smallest y
    np.testing.assert_allclose(np.diff(t["height"], axis=1), 0.0, atol=1e-9)


def test_truth_ignores_vegetation():
    t = get_scene("vegetation").truth(-60, -60, (120, 120), 0.3)
    assert not t["lethal"].any()
    assert np.all(t["slope"] == 0.0)
    assert t["vegetation"].any() and not t["vegetation"].all()
    assert np.all(t["vegetation"] == (t["canopy"] > 0.02))


def test_surface_grid_samples_the_surface():
    scene = get_scene("berms")
    g = scene.surface_grid
    rng = np.random.default_rng(1)
    idx = rng.integers(0, g.values.shape[0], size=(200, 2))
    x = g.x0 + idx[:, 1] * g.resolution_m
    y = g.y0 + idx[:, 0] * g.resolution_m
    np.testing.assert_allclose(g.lookup(x, y), scene.surface(x, y), atol=1e-4)
    assert np.all(np.isneginf(g.lookup(np.array([scene.half_extent_m + 1.0]), np.array([0.0]))))


@pytest.mark.parametrize("name", [n for n in SCENES if n != "plane"])
def test_every_scene_has_drivable_path_and_real_lethal_features(name):
    scene = get_scene(name)
    assert isinstance(scene, Scene)
    path = np.asarray(scene.path)
    s = np.linspace(0.0, 1.0, 400)[:, None]
    pts = np.concatenate([a + s * (b - a) for a, b in zip(path[:-1], path[1:])])
    h = 0.15
    gx = (scene.ground(pts[:, 0] + h, pts[:, 1]) - scene.ground(pts[:, 0] - h, pts[:, 1])) / (2 * h)
    gy = (scene.ground(pts[:, 0], pts[:, 1] + h) - scene.ground(pts[:, 0], pts[:, 1] - h)) / (2 * h)
    if name != "hillside":  # whose path is the straight line across its 22 deg flanks, for the planner to refuse
        assert np.degrees(np.arctan(np.hypot(gx, gy))).max() < 16.7, "the path crosses lethal ground"
    # The sensor (2 m up) stays above the canopy it drives through.
    assert np.max(scene.canopy(pts[:, 0], pts[:, 1])) < 1.5
    t = scene.truth(-100, -100, (200, 200), 0.3)
    if name == "vegetation":
        assert not t["lethal"].any()
    else:
        assert t["lethal"].sum() * 0.09 > 50.0  # tens of square metres at least


def test_get_scene_names_the_choices():
    with pytest.raises(ValueError, match="street"):
        get_scene("moon")


def test_profiles():
    d = np.linspace(-5, 10, 3001)
    r = ramp(d, 4.0, 0.3)
    assert r[0] == pytest.approx(0.0, abs=1e-6) and r[-1] == pytest.approx(1.0, abs=1e-6)
    assert np.max(np.diff(r) / np.diff(d)) == pytest.approx(0.25, rel=0.02)
    s = smoothstep(d, 2.0)
    assert np.all(np.diff(s) >= 0) and np.max(np.diff(s) / np.diff(d)) == pytest.approx(0.75, rel=0.01)


def test_the_hillside_is_a_ridge_with_22_deg_flanks_between_start_and_goal():
    scene = get_scene("hillside")
    t = scene.truth(-50, -60, (120, 100), 0.3)
    y = (-60 + np.arange(120) + 0.5) * 0.3
    slope = np.degrees(t["slope"][:, 50])
    np.testing.assert_allclose(slope[np.abs(y) < 0.8], 0.0, atol=0.5)  # the flat top
    np.testing.assert_allclose(slope[(np.abs(y) > 3.3) & (np.abs(y) < 8.1)], 22.0, atol=0.2)
    np.testing.assert_allclose(slope[np.abs(y) > 10.5], 0.0, atol=0.5)
    assert np.all(np.abs(np.degrees(t["slope_dir"][(y > 3.3) & (y < 8.1), 50]) + 90.0) < 0.5)  # falls north
    (x0, y0), (x1, y1) = scene.path[0], scene.path[-1]
    assert y0 < -9 and y1 > 9, "start and goal lie on either side of the ridge"
    assert all(np.ptp(t["slope"][:, c]) == pytest.approx(np.ptp(t["slope"][:, 0]), abs=1e-6) for c in (20, 80))


def test_test6_puts_a_lethal_berm_across_the_straight_line_and_leaves_a_way_round():
    scene = get_scene("test6")
    t = scene.truth(-60, -80, (160, 120), 0.3)
    x = (-60 + np.arange(120) + 0.5) * 0.3
    y = (-80 + np.arange(160) + 0.5) * 0.3
    row0 = int(np.argmin(np.abs(y)))
    assert t["lethal"][row0][(x > -12) & (x < 12)].any(), "the straight line crosses lethal ground"
    assert 2.4 < scene.ground(np.array([0.0]), np.array([0.0]))[0] <= 2.5
    clear = np.abs(y) > 13.0
    assert not t["lethal"][clear].any(), "beyond the berm's ends the ground is clear"
    assert scene.path[0] == (-12.0, 0.0) and scene.path[-1] == (12.0, 0.0)
