"""Refining a segmentation's ground labels: elevated tops and object bases go, ground stays.

Hand-made clouds in the sensor frame (z up, the ground at z = 0 here) with hand-made labels, so
each test holds one mistake of a plane fit and nothing else.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from slopemap.segment import SegmentationParams
from slopemap.segment.refine import Refinement, refine_ground

P = SegmentationParams()
CAR = (5.0, 9.5, 1.0, 2.8, 1.5)  # x0, x1, y0, y1 (m), height (m): a parked car's box


def _refine(xyz: np.ndarray, ground: np.ndarray, **kw) -> tuple[np.ndarray, np.ndarray]:
    return refine_ground(xyz.astype(np.float32), ground, dataclasses.replace(Refinement.of(P), **kw))


def _grid(x0, x1, y0, y1, step_m=0.1):
    x, y = np.meshgrid(np.arange(x0, x1, step_m), np.arange(y0, y1, step_m))
    return x.ravel(), y.ravel()


def _plane_round(box, z_of=lambda x, y: np.zeros_like(x), extent=12.0):
    """Ground points round ``box`` (x0, x1, y0, y1), none under it; float64 (N, 3)."""
    x, y = _grid(-extent, extent, -extent, extent)
    x0, x1, y0, y1 = box[:4]
    out = (x < x0) | (x > x1) | (y < y0) | (y > y1)
    return np.column_stack([x[out], y[out], z_of(x[out], y[out])])


def _car_top(box=CAR, step_m=0.1):
    x0, x1, y0, y1, h = box
    x, y = _grid(x0 + 0.05, x1, y0 + 0.05, y1, step_m)
    return np.column_stack([x, y, np.full(len(x), h)])


def _car_side(box=CAR, z0=0.0):
    """The near side (y = y0) from ``z0`` to the top, every 5 cm."""
    x0, x1, y0, _, h = box
    x, z = np.meshgrid(np.arange(x0, x1, 0.1), np.arange(z0, h, 0.05))
    return np.column_stack([x.ravel(), np.full(x.size, y0), z.ravel()])


def test_a_roof_called_ground_is_taken_off_and_the_ground_round_it_stays():
    ground, roof, side = _plane_round(CAR), _car_top(), _car_side(z0=0.3)
    xyz = np.vstack([ground, roof, side])
    labels = np.r_[np.ones(len(ground) + len(roof), bool), np.zeros(len(side), bool)]
    refined, hag = _refine(xyz, labels)
    assert refined[: len(ground)].all()
    assert not refined[len(ground) : len(ground) + len(roof)].any()
    # The roof's points are now the obstacle they are, 1.5 m above the ground.
    assert np.median(hag[len(ground) : len(ground) + len(roof)]) == pytest.approx(1.5, abs=0.05)


def test_the_crest_of_a_steep_hill_is_ground():
    # A 3 m ridge with 35 deg flanks, every point ground: one component, linked over its flanks.
    x, y = _grid(-12.0, 12.0, -12.0, 12.0)
    z = np.maximum(0.0, 3.0 - np.abs(x) * np.tan(np.radians(35.0)))
    refined, _ = _refine(np.column_stack([x, y, z]), np.ones(len(x), bool))
    assert refined.all()


def test_ground_beyond_a_shadow_is_ground_at_any_height_a_slope_gives_it():
    # A 2 m shadow across a 20 deg slope: the far side is 0.7 m higher, with no ground between.
    x, y = _grid(-12.0, 12.0, -12.0, 12.0)
    keep = (x < 2.0) | (x > 4.0)
    x, y = x[keep], y[keep]
    refined, _ = _refine(np.column_stack([x, y, np.tan(np.radians(20.0)) * x]), np.ones(len(x), bool))
    assert refined.all()


def test_a_raised_platform_larger_than_the_largest_top_stays_ground():
    big = (-3.0, 7.0, -3.0, 7.0, 1.0)  # 100 m^2, 1 m up: a terrace, not a roof
    ground, top = _plane_round(big), _car_top(big)
    refined, _ = _refine(np.vstack([ground, top]), np.ones(len(ground) + len(top), bool))
    assert refined[: len(ground)].all()
    # Only the edge's points that share a cell with the ground below go.
    inner = (np.abs(top[:, 0] - 2.0) < 4.6) & (np.abs(top[:, 1] - 2.0) < 4.6)
    assert refined[len(ground) :][inner].all()
    refined, _ = _refine(np.vstack([ground, top]), np.ones(len(ground) + len(top), bool), max_area_m2=150.0)
    assert not refined[len(ground) :].any()


def test_a_few_roof_points_with_nothing_seen_round_them_are_not_ground():
    # A far roof hit by two rings: a strip 1.5 m above ground that no ground cell is near.
    ground = _plane_round((3.0, 12.0, -1.0, 6.0), extent=14.0)
    x = np.arange(6.0, 7.0, 0.1)
    fragment = np.column_stack([np.r_[x, x], np.r_[np.full(len(x), 2.0), np.full(len(x), 2.1)],
                                np.full(2 * len(x), 1.5)])
    low = fragment + [0.0, 1.5, -1.5]  # the same strip at ground height: far ground, kept
    xyz = np.vstack([ground, fragment, low])
    refined, _ = _refine(xyz, np.ones(len(xyz), bool))
    n = len(ground)
    assert refined[:n].all()
    assert not refined[n : n + len(fragment)].any()
    assert refined[n + len(fragment) :].all()


def test_an_objects_base_is_trimmed_only_in_cells_with_an_obstacle():
    ground = _plane_round(CAR)
    side = _car_side()  # from z = 0: its lowest points lie in the plane's band
    base = side[:, 2] <= 0.12
    xyz = np.vstack([ground, side])
    labels = np.r_[np.ones(len(ground), bool), base]
    refined, hag = _refine(xyz, labels)
    n = len(ground)
    assert refined[:n].all()
    trimmed = base & (side[:, 2] > P.base_tol_m + 0.01)
    assert trimmed.any() and not refined[n:][trimmed].any()
    assert (hag[n:][trimmed] > P.base_tol_m).all()
    # The same raised points in the open, with no obstacle in their cells, are left as they are.
    bump = np.column_stack([np.arange(-8.0, -7.0, 0.1), np.full(10, -8.0), np.full(10, 0.1)])
    refined, _ = _refine(np.vstack([ground, bump]), np.ones(len(ground) + 10, bool))
    assert refined.all()


def test_refinement_off_leaves_the_labels_and_no_ground_is_no_error():
    from slopemap.segment.base import finish

    ground, roof = _plane_round(CAR), _car_top()
    xyz = np.vstack([ground, roof]).astype(np.float32)
    labels = np.ones(len(xyz), bool)
    off = finish(xyz, labels, SegmentationParams(refine=False), "test")
    assert off.ground.all() and (off.height_above_ground_m == 0).all()
    on = finish(xyz, labels, P, "test")
    assert not on.ground[len(ground) :].any() and on.refined_off == len(roof) and off.refined_off == 0
    none, hag = _refine(xyz, np.zeros(len(xyz), bool))
    assert not none.any() and np.isnan(hag).all()


@pytest.mark.parametrize("field, value", [
    ("refine_cell_m", 0.0), ("elevated_step_m", -0.1), ("elevated_max_area_m2", float("inf")),
    ("fragment_max_area_m2", -1.0), ("base_tol_m", float("nan")), ("refine", 1),
])
def test_bad_refinement_params_are_refused_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        SegmentationParams(**{field: value})


def test_a_low_rock_stands_as_high_as_it_is_once_its_base_is_trimmed():
    # A 0.6 m rock, 0.45 m high: the bottom 0.25 m of its faces lie in the plane band (ground).
    x0, x1, y0, y1, h = 4.0, 4.6, -0.3, 0.3, 0.45
    ground = _plane_round((x0, x1, y0, y1))
    z = np.arange(0.0, h, 0.01)  # a dense scan of its faces: its base outweighs the ground round it
    faces = np.vstack([np.column_stack([np.full(len(z), x), np.full(len(z), y), z])
                       for x in (x0, x1) for y in np.arange(y0, y1, 0.05)])
    top = _car_top((x0, x1, y0, y1, h), step_m=0.05)
    xyz = np.vstack([ground, faces, top])
    labels = np.r_[np.ones(len(ground), bool), faces[:, 2] <= 0.25, np.zeros(len(top), bool)]
    refined, hag = _refine(xyz, labels)
    assert refined[: len(ground)].all()
    assert np.median(hag[-len(top) :]) == pytest.approx(h, abs=0.05)


def test_a_canopy_over_the_floor_trims_no_ground_beneath_it():
    # A rough floor (ground points up to 0.1 m above each cell's lowest) under a crown 6 m up:
    # crown points are no obstacle (above obstacle_max_m), so no cell holds a base to trim.
    rng = np.random.default_rng(1)
    x, y = _grid(-6.0, 6.0, -6.0, 6.0)
    floor = np.column_stack([x, y, rng.uniform(0.0, 0.1, len(x))])
    cx, cy = _grid(-4.0, 4.0, -4.0, 4.0, step_m=0.3)
    crown = np.column_stack([cx, cy, np.full(len(cx), 6.0)])
    xyz = np.vstack([floor, crown])
    labels = np.r_[np.ones(len(floor), bool), np.zeros(len(crown), bool)]
    refined, _ = _refine(xyz, labels, obstacle_max_m=P.obstacle_max_m)
    assert refined[:len(floor)].all()
    # The same crown down at 1.5 m, in the way, stands on the floor: the bases under it go.
    low = crown.copy()
    low[:, 2] = 1.5
    refined, _ = _refine(np.vstack([floor, low]), labels, obstacle_max_m=P.obstacle_max_m)
    assert not refined[:len(floor)].all()
