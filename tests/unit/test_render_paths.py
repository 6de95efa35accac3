"""Driven paths drawn where they were driven, north up, and roll and pitch plotted on the side of
zero they were felt."""

from __future__ import annotations

import numpy as np
import pytest

from slopemap import render
from slopemap.render.paths import GOAL_BGR, ROLL_BGR, TRACK_BGR, to_pixels

R, S = 0.5, 4  # m per cell, px per cell


def _layers(rows=20, cols=30):
    return {"slope": np.zeros((rows, cols), np.float32), "lethal": np.zeros((rows, cols), np.uint8)}


def test_world_points_land_on_their_cells_north_up():
    px = to_pixels(np.array([[0.0, 0.0], [10.25, 2.25]]), (0.0, 0.0), R, rows=20, scale=S)
    assert px[0].tolist() == [0, 80]  # the min corner is the image's bottom left
    assert px[1].tolist() == [82, 62]  # cell (row 4, col 20) centre: x 20.5 * 4, y (20 - 4.5) * 4


def test_the_track_and_the_goal_are_drawn_where_they_are():
    track = np.array([[1.0, 5.0], [14.0, 5.0]])  # along row 10, x from 1 to 14 m
    marks = render.PathMarks(track, start_xy_m=(1.0, 5.0), goal_xy_m=(12.0, 8.0))
    img = render.render_path_panel(_layers(), (0.0, 0.0), R, marks, title="t", scale=S)
    top = 22  # the title strip
    key_px = render.legend_strip(30 * S).shape[0]
    assert img.shape[0] == top + 20 * S + 22 + key_px and img.shape[1] == 30 * S
    y = top + int(round((20 - 10) * S))
    assert tuple(img[y, 60]) == TRACK_BGR  # x 7.5 m on the track
    gx, gy = to_pixels(np.array([[12.0, 8.0]]), (0.0, 0.0), R, 20, S)[0]
    assert tuple(img[top + gy, gx + 4]) == GOAL_BGR  # an arm of the cross
    assert tuple(img[top + 2 * S, 60]) != TRACK_BGR  # far from the track: the map's own colour


def test_positive_roll_plots_above_zero_and_the_axes_keep_their_span():
    d = np.linspace(0.0, 10.0, 50)
    img = render.attitude_plot(d, np.full(50, 20.0), np.zeros(50), width=300, height=150, span_deg=40.0)
    red = np.all(img == ROLL_BGR, axis=2)
    rows = np.nonzero(red.any(axis=1))[0]
    zero_row = 18 + (150 - 18 - 20) / 2
    assert rows.size and rows.max() < zero_row and abs(rows.mean() - (zero_row - 0.25 * (150 - 38))) < 3


def test_the_plot_needs_one_value_per_point():
    with pytest.raises(ValueError, match="same length"):
        render.attitude_plot([0.0, 1.0], [0.0], [0.0, 0.0], width=100)
