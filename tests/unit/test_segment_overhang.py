"""Overhangs: a point some farther ray passed under is not ground; the crest of a hill is."""

from __future__ import annotations

import concurrent.futures

import numpy as np
import pytest

from slopemap.segment.overhang import PassedUnder, passed_under


def _rays(elevation_deg: np.ndarray, reach_m: np.ndarray, azimuth_deg: float = 30.0) -> np.ndarray:
    """Returns along one azimuth from a sensor at the origin, at the given elevations and ranges."""
    e, az = np.radians(elevation_deg), np.radians(azimuth_deg)
    r = reach_m * np.cos(e)
    return np.column_stack([r * np.cos(az), r * np.sin(az), reach_m * np.sin(e)]).astype(np.float32)


def test_a_crowns_underside_that_rays_went_on_below_is_no_ground():
    floor = _rays(np.full(5, -5.0), np.array([14.0, 16.0, 18.0, 20.0, 22.0]))  # z about -1.2 to -1.9 m
    crown = _rays(np.array([14.0]), np.array([10.0]))  # 2.4 m up at 9.7 m out
    xyz = np.vstack([floor, crown])
    called = np.ones(len(xyz), bool)  # a plane fit called them all ground
    assert passed_under(xyz, called, 0.5).tolist() == [False] * 5 + [True]


def test_the_crest_of_a_hill_is_ground_the_rays_beyond_pass_over_it():
    x = np.linspace(3.0, 30.0, 60)
    z = 3.0 * np.exp(-((x - 12.0) / 3.0) ** 2) - 1.5  # a 3 m hill 12 m out
    # What the sensor sees: the hill's near face and crest, and beyond it only what the crest
    # does not hide (the ray over the crest comes down farther out).
    crest_tan = max((z - 0.0) / x)
    seen = (z / x) >= np.maximum.accumulate(z / x) - 1e-9
    xyz = np.column_stack([x[seen], np.zeros(seen.sum()), z[seen]]).astype(np.float32)
    assert crest_tan > 0 and not passed_under(xyz, np.ones(len(xyz), bool), 0.5).any()


def test_a_ray_below_by_less_than_the_margin_leaves_the_point():
    near = np.array([[10.0, 0.0, 0.0]], np.float32)
    far = np.array([[20.0, 0.0, -0.6]], np.float32)  # its ray is 0.3 m below the near point at 10 m
    xyz = np.vstack([near, far])
    assert not passed_under(xyz, np.ones(2, bool), 0.5).any()
    assert passed_under(xyz, np.ones(2, bool), 0.2).tolist() == [True, False]


def test_only_candidates_are_marked_and_other_azimuths_do_not_count():
    crown = _rays(np.array([14.0]), np.array([10.0]), azimuth_deg=30.0)
    elsewhere = _rays(np.array([-5.0]), np.array([20.0]), azimuth_deg=120.0)
    under = _rays(np.array([-5.0]), np.array([20.0]), azimuth_deg=30.0)
    xyz = np.vstack([crown, elsewhere])
    assert not passed_under(xyz, np.ones(2, bool), 0.5).any()
    xyz = np.vstack([crown, under, np.full((1, 3), np.nan, np.float32)])
    assert not passed_under(xyz, np.array([False, True, True]), 0.5).any()


def _crown_over_floor() -> np.ndarray:
    floor = _rays(np.full(5, -5.0), np.array([14.0, 16.0, 18.0, 20.0, 22.0]))
    return np.vstack([floor, _rays(np.array([14.0]), np.array([10.0]))])


def test_the_test_run_on_a_worker_holds_it_and_gives_the_labels_of_the_caller():
    xyz = _crown_over_floor()
    with concurrent.futures.ThreadPoolExecutor(1) as worker:
        test = PassedUnder(xyz, 0.5, executor=worker)
        test.hold()
        assert test.of(np.ones(len(xyz), bool)).tolist() == passed_under(xyz, np.ones(len(xyz), bool), 0.5).tolist()


def test_without_a_worker_the_test_holds_at_once():
    test = PassedUnder(_crown_over_floor(), 0.5)
    test.hold()
    assert test.of(np.ones(6, bool))[-1]


def test_an_error_of_the_azimuths_on_the_worker_releases_hold_and_is_raised_by_the_labels(monkeypatch):
    def broken(y, x):
        raise FloatingPointError("azimuths")

    monkeypatch.setattr(np, "arctan2", broken)
    with concurrent.futures.ThreadPoolExecutor(1) as worker:
        test = PassedUnder(_crown_over_floor(), 0.5, executor=worker)
        test.hold()
        with pytest.raises(FloatingPointError, match="azimuths"):
            test.of(np.ones(6, bool))
