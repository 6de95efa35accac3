"""Driven paths on the map, in the paper's style (its Figures 13 and 14), and what the vehicle felt.

- :func:`render_path_panel`: the map window (paper colours, north up) with the driven track, the
  start and the goal drawn on it.
- :func:`attitude_plot`: roll and pitch along the track against distance driven, with the roll limit.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence

import cv2
import numpy as np

from slopemap.core.params import LethalParams
from slopemap.render.maps import Decor, _text_strip, legend_strip, render_map, scale_bar_strip

TRACK_BGR = (0, 140, 255)  # orange: reads on grey, black and blue
GOAL_BGR = (0, 170, 0)
START_BGR = (200, 80, 0)
ROLL_BGR = (40, 40, 220)
PITCH_BGR = (200, 110, 0)


def to_pixels(xy_m: np.ndarray, origin_m: tuple[float, float], resolution_m: float, rows: int,
              scale: int) -> np.ndarray:
    """int32 ``(M, 2)`` pixel ``(x, y)`` of world points ``(M, 2)`` m on a north-up map image of
    ``rows`` cells drawn ``scale`` px each (the image row 0 is the window's largest y)."""
    xy = np.asarray(xy_m, np.float64).reshape(-1, 2)
    px = (xy[:, 0] - origin_m[0]) / resolution_m * scale
    py = (rows - (xy[:, 1] - origin_m[1]) / resolution_m) * scale
    return np.stack([np.round(px), np.round(py)], axis=1).astype(np.int32)


@dataclasses.dataclass(frozen=True)
class PathMarks:
    """What :func:`render_path_panel` draws on the map, map frame.

    Attributes:
        track_xy_m: ``(M, 2)`` the driven positions, m.
        start_xy_m, goal_xy_m: m.
        vehicle_yaw_rad: the vehicle's final heading (an arrow at the track's end), rad; None: no arrow.
    """

    track_xy_m: np.ndarray
    start_xy_m: tuple[float, float]
    goal_xy_m: tuple[float, float]
    vehicle_yaw_rad: float | None = None


def render_path_panel(layers: Mapping[str, np.ndarray], origin_m: tuple[float, float], resolution_m: float,
                      marks: PathMarks, *, title: str, lethal_slope_deg: float = LethalParams.lethal_slope_deg,
                      scale: int = 3) -> np.ndarray:
    """The map with the driven track (orange), the start (blue ring) and the goal (green cross).

    Args:
        layers: the map's layers (``slope``, ``lethal``...), ``(rows, cols)``, row 0 at min y.
        origin_m: min corner of cell ``[0, 0]``, m.
        resolution_m: cell side, m.
        marks: the track, the start, the goal and the final heading.
        title: the strip above the map.
        lethal_slope_deg, scale: as :func:`slopemap.render.render_map`.

    Returns:
        BGR uint8 image: title, map, scale bar, legend.
    """
    img = render_map(layers, Decor(scale=scale), lethal_slope_deg=lethal_slope_deg)
    rows = next(iter(layers.values())).shape[0]
    thick = max(2, scale // 2 + 1)
    pts = to_pixels(marks.track_xy_m, origin_m, resolution_m, rows, scale)
    if len(pts) > 1:
        cv2.polylines(img, [pts.reshape(-1, 1, 2)], False, TRACK_BGR, thick, cv2.LINE_AA)
    s = to_pixels(np.array([marks.start_xy_m]), origin_m, resolution_m, rows, scale)[0]
    g = to_pixels(np.array([marks.goal_xy_m]), origin_m, resolution_m, rows, scale)[0]
    size = 3 * scale + 2
    cv2.circle(img, tuple(int(v) for v in s), size, START_BGR, thick, cv2.LINE_AA)
    cv2.drawMarker(img, tuple(int(v) for v in g), GOAL_BGR, cv2.MARKER_CROSS, 3 * size, thick + 1, cv2.LINE_AA)
    yaw = marks.vehicle_yaw_rad
    if len(pts) and yaw is not None:
        end = pts[-1]
        tip = (int(round(end[0] + 2 * size * math.cos(yaw))), int(round(end[1] - 2 * size * math.sin(yaw))))
        cv2.arrowedLine(img, (int(end[0]), int(end[1])), tip, TRACK_BGR, thick, cv2.LINE_AA, tipLength=0.4)
    width = img.shape[1]
    return np.vstack([_text_strip(title, width), img, scale_bar_strip(width, resolution_m, scale),
                      legend_strip(width)])


def attitude_plot(distance_m: Sequence[float], roll_deg: Sequence[float], pitch_deg: Sequence[float], *,
                  width: int, height: int = 150, roll_limit_deg: float | None = None,
                  span_deg: float | None = None) -> np.ndarray:
    """Roll (red) and pitch (blue) against the distance driven, with dashed lines at +-roll limit.

    Args:
        distance_m, roll_deg, pitch_deg: one value per track point (same length); roll positive
            left side up, pitch positive nose up (as labelled).
        width, height: the image's size, px.
        roll_limit_deg: drawn as dashed lines at +- it, when given.
        span_deg: the y axis covers +- this, deg (default: the data's largest magnitude, rounded up
            to 10, at least 10), so several plots can share one scale.

    Returns:
        BGR uint8 ``(height, width, 3)``.
    """
    d = np.asarray(distance_m, np.float64)
    roll, pitch = np.asarray(roll_deg, np.float64), np.asarray(pitch_deg, np.float64)
    if not (len(d) == len(roll) == len(pitch)):
        raise ValueError(f"distance, roll and pitch must have the same length, got {len(d)}, {len(roll)}, {len(pitch)}")
    img = np.full((height, width, 3), 255, np.uint8)
    left, right, top, bottom = 34, 8, 18, 20
    if span_deg is None:
        peak = max([10.0, *(np.abs(a).max() for a in (roll, pitch) if a.size)])
        span_deg = 10.0 * math.ceil(peak / 10.0)
    d_max = float(d.max()) if d.size and d.max() > 0 else 1.0

    def xy(dist: np.ndarray, deg: np.ndarray) -> np.ndarray:
        x = left + dist / d_max * (width - left - right)
        y = top + (span_deg - np.clip(deg, -span_deg, span_deg)) / (2 * span_deg) * (height - top - bottom)
        return np.stack([np.round(x), np.round(y)], axis=1).astype(np.int32)

    font = cv2.FONT_HERSHEY_SIMPLEX
    for tick in np.arange(-span_deg, span_deg + 1e-9, 10.0):
        (x0, y0), (x1, _) = xy(np.array([0.0, d_max]), np.array([tick, tick]))
        cv2.line(img, (int(x0), int(y0)), (int(x1), int(y0)), (0, 0, 0) if tick == 0 else (215, 215, 215), 1)
        cv2.putText(img, f"{tick:+.0f}" if tick else "0", (2, int(y0) + 4), font, 0.35, (0, 0, 0), 1, cv2.LINE_AA)
    if roll_limit_deg is not None:
        for sign in (1.0, -1.0):
            (x0, y0), (x1, _) = xy(np.array([0.0, d_max]), np.array([sign * roll_limit_deg] * 2))
            for xs in range(int(x0), int(x1), 8):
                cv2.line(img, (xs, int(y0)), (min(xs + 4, int(x1)), int(y0)), ROLL_BGR, 1)
    for series, colour in ((pitch, PITCH_BGR), (roll, ROLL_BGR)):
        if series.size > 1:
            cv2.polylines(img, [xy(d, series).reshape(-1, 1, 2)], False, colour, 2, cv2.LINE_AA)
    label = ("roll (red, left up +), pitch (blue, nose up +), deg"
             + (f"; roll limit +-{roll_limit_deg:g}" if roll_limit_deg else ""))
    cv2.putText(img, label, (left, 12), font, 0.38, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, f"distance driven, 0 .. {d_max:.0f} m", (left, height - 6), font, 0.38, (0, 0, 0), 1,
                cv2.LINE_AA)
    return img
