"""The obstacle layer: a cell an obstacle point falls in is an obstacle until a scan sees ground
there and no obstacle; folded into cost and lethal only when asked; absent unless enabled."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from slopemap.core import layers
from slopemap.core.mapper import SlopeMapper
from slopemap.core.params import CoreParams, GridParams, ObstacleParams
from slopemap.core.pose import Pose

R = 0.5
VEHICLE = Pose(0, (0.0, 0.0, 0.0))


def _params(**kw) -> CoreParams:
    return dataclasses.replace(CoreParams(grid=GridParams(resolution_m=R, size_m=20.0)),
                               obstacles=ObstacleParams(enabled=True, **kw))


def _ground(exclude_box: bool = True) -> np.ndarray:
    x, y = np.meshgrid(np.arange(-9.0, 9.0, 0.1), np.arange(-9.0, 9.0, 0.1))
    keep = ~((x > 2.95) & (x < 4.05) & (np.abs(y) < 0.55)) if exclude_box else np.ones(x.shape, bool)
    return np.column_stack([x[keep], y[keep], np.zeros(int(keep.sum()))]).astype(np.float32)


BOX = np.array([[3.25, 0.0, 1.0], [3.75, 0.25, 1.2], [3.25, -0.25, 0.8]], np.float32)


def _cell(snap, x, y):
    return int((y - snap.origin_m[1]) // R), int((x - snap.origin_m[0]) // R)


def test_an_obstacle_point_marks_its_cell_and_only_its_cell():
    snap = SlopeMapper(_params()).update(_ground(), None, VEHICLE, obstacle_xyz_map=BOX)
    obstacle = snap.layers[layers.OBSTACLE]
    assert obstacle.dtype == np.uint8
    assert obstacle[_cell(snap, 3.25, 0.0)] == 1 and obstacle[_cell(snap, 3.75, 0.25)] == 1
    assert obstacle[_cell(snap, -3.0, 0.0)] == 0  # ground seen: known free of obstacles
    assert (obstacle == 1).sum() == 3
    assert obstacle[0, 0] == 0 or obstacle[0, 0] == layers.UNKNOWN_U8


def test_an_obstacle_stays_while_unseen_and_goes_when_ground_is_seen_there():
    mapper = SlopeMapper(_params())
    mapper.update(_ground(), None, VEHICLE, obstacle_xyz_map=BOX)
    snap = mapper.update(_ground(), None, VEHICLE)  # the box hidden: no points there at all
    assert snap.layers[layers.OBSTACLE][_cell(snap, 3.25, 0.0)] == 1
    snap = mapper.update(_ground(exclude_box=False), None, VEHICLE)  # ground where it stood
    assert snap.layers[layers.OBSTACLE][_cell(snap, 3.25, 0.0)] == 0


def test_in_cost_an_obstacle_is_lethal_and_otherwise_the_cost_is_untouched():
    folded = SlopeMapper(_params(in_cost=True)).update(_ground(), None, VEHICLE, obstacle_xyz_map=BOX)
    plain = SlopeMapper(_params()).update(_ground(), None, VEHICLE, obstacle_xyz_map=BOX)
    c = _cell(folded, 3.25, 0.0)
    assert folded.layers[layers.COST][c] == layers.COST_LETHAL and folded.layers[layers.LETHAL][c] == 1
    assert plain.layers[layers.COST][c] != layers.COST_LETHAL
    other = folded.layers[layers.OBSTACLE] != 1
    assert np.array_equal(folded.layers[layers.COST][other], plain.layers[layers.COST][other])


def test_without_core_obstacles_there_is_no_layer_and_obstacle_points_are_ignored():
    p = CoreParams(grid=GridParams(resolution_m=R, size_m=20.0))
    a = SlopeMapper(p).update(_ground(), None, VEHICLE, obstacle_xyz_map=BOX)
    b = SlopeMapper(p).update(_ground(), None, VEHICLE)
    assert layers.OBSTACLE not in a.layers
    assert all(a.layers[n].tobytes() == b.layers[n].tobytes() for n in a.layers)


def _ground_without(x0: float, x1: float, y0: float, y1: float) -> np.ndarray:
    x, y = np.meshgrid(np.arange(-9.0, 9.0, 0.1), np.arange(-9.0, 9.0, 0.1))
    keep = ~((x > x0) & (x < x1) & (y > y0) & (y < y1))
    return np.column_stack([x[keep], y[keep], np.zeros(int(keep.sum()))]).astype(np.float32)


# Two pieces of one outline with a cell between them that no point falls in (a roof's middle).
PIECES = np.array([[3.25, 0.25, 1.4], [4.25, 0.25, 1.4]], np.float32)


def test_an_unseen_cell_between_pieces_of_an_outline_is_an_obstacle_too():
    snap = SlopeMapper(_params(in_cost=True)).update(_ground_without(2.95, 4.55, -0.05, 0.55), None, VEHICLE,
                                                    obstacle_xyz_map=PIECES)
    middle = _cell(snap, 3.75, 0.25)
    assert snap.layers[layers.OBSTACLE][middle] == 1
    assert snap.layers[layers.COST][middle] == layers.COST_LETHAL
    off = SlopeMapper(_params(in_cost=True, close_gaps_m=0.0)).update(
        _ground_without(2.95, 4.55, -0.05, 0.55), None, VEHICLE, obstacle_xyz_map=PIECES)
    assert off.layers[layers.OBSTACLE][middle] == layers.UNKNOWN_U8


def test_a_gap_where_ground_was_seen_is_not_closed_over():
    mapper = SlopeMapper(_params())
    mapper.update(_ground_without(3.05, 3.45, -0.05, 0.55), None, VEHICLE)  # ground seen in the middle
    snap = mapper.update(_ground_without(2.95, 4.55, -0.05, 0.55), None, VEHICLE, obstacle_xyz_map=PIECES)
    assert snap.layers[layers.OBSTACLE][_cell(snap, 3.75, 0.25)] == 0
    assert snap.layers[layers.OBSTACLE][_cell(snap, 3.25, 0.25)] == 1


def test_a_bad_gap_width_is_refused_naming_the_key():
    with pytest.raises(ValueError, match="close_gaps_m"):
        ObstacleParams(close_gaps_m=-1.0)


def test_the_fill_neither_starts_from_nor_crosses_an_obstacle():
    # A car's near side seen at y = 0.25, its body behind (y 0.5 to 1.5) unseen, ground beyond it.
    side = np.array([[x, 0.25, 1.0] for x in np.arange(2.25, 5.0, 0.5)], np.float32)
    ground = _ground_without(1.95, 5.05, -0.05, 1.55)
    blocked = SlopeMapper(_params(in_cost=True)).update(ground, None, VEHICLE, obstacle_xyz_map=side)
    filled = SlopeMapper(_params(in_cost=True, ground_beneath_unknown=False)).update(ground, None, VEHICLE,
                                                                       obstacle_xyz_map=side)
    body = _cell(blocked, 3.75, 1.25)
    assert blocked.layers[layers.COST][body] == layers.UNKNOWN_COST
    assert filled.layers[layers.COST][body] == layers.COST_FREE  # the paper's fill bridges the car
    assert blocked.layers[layers.COST][_cell(blocked, 3.75, 0.25)] == layers.COST_LETHAL
    # Away from the car the two maps are the same.
    far = _cell(blocked, -5.0, -5.0)
    assert blocked.layers[layers.SLOPE][far] == filled.layers[layers.SLOPE][far]


def test_ground_next_to_a_thin_obstacles_points_does_not_clear_it():
    mapper = SlopeMapper(_params())
    trunk = np.array([[3.25, 0.25, 1.5]], np.float32)
    mapper.update(_ground(), None, VEHICLE, obstacle_xyz_map=trunk)
    # Seen from the other side: its points fall in the next cell, and ground in its own.
    beside = np.array([[3.75, 0.25, 1.5]], np.float32)
    snap = mapper.update(_ground(exclude_box=False), None, VEHICLE, obstacle_xyz_map=beside)
    assert snap.layers[layers.OBSTACLE][_cell(snap, 3.25, 0.25)] == 1
    snap = mapper.update(_ground(exclude_box=False), None, VEHICLE)  # gone: nothing stands there
    assert snap.layers[layers.OBSTACLE][_cell(snap, 3.25, 0.25)] == 0


def test_the_ground_fused_before_an_obstacle_stood_there_is_forgotten_while_hidden():
    mapper = SlopeMapper(_params())
    snap = mapper.update(_ground(exclude_box=False), None, VEHICLE)  # open ground where the car will stand
    cell = _cell(snap, 3.25, 0.0)
    assert np.isfinite(snap.layers[layers.SLOPE][cell])
    snap = mapper.update(_ground(), None, VEHICLE, obstacle_xyz_map=BOX)  # parked: its ground hidden
    assert np.isnan(snap.layers[layers.SLOPE][cell])
    assert snap.layers[layers.OBSTACLE][cell] == 1
    kept = SlopeMapper(_params(ground_beneath_unknown=False))
    kept.update(_ground(exclude_box=False), None, VEHICLE)
    assert np.isfinite(kept.update(_ground(), None, VEHICLE, obstacle_xyz_map=BOX).layers[layers.SLOPE][cell])


def test_an_obstacle_by_the_windows_edge_does_not_grow_along_it():
    # OpenCV's default border keeps an erosion off the edge, so a closing there would add the edge
    # cell next to an obstacle each update, and the moving window would drag it into a trail.
    snap = SlopeMapper(_params()).update(_ground(), None, VEHICLE, obstacle_xyz_map=np.array([[9.25, 0.25, 1.0]],
                                                                                            np.float32))
    obstacle = snap.layers[layers.OBSTACLE] == 1
    assert _cell(snap, 9.25, 0.25)[1] == obstacle.shape[1] - 2  # the column before the edge
    assert obstacle.sum() == 1
