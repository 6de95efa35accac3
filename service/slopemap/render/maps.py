"""Slope maps as images, in the paper's colours.

Traversable slope is grey, light for flat to dark at the lethal threshold; lethal slope is red;
candidate slopes removed as vegetation are light pink; unknown cells are a dark blue-grey
checker, so they can never be read as flat. Images are BGR uint8 (OpenCV's order), north up: the
map's row 0 (smallest y) is the image's bottom row.

Any other single layer has :func:`render_layer`: ``cost`` in the same colours (free light, graded
grey, lethal red), the rest as a grey ramp of their finite values. Given the cell size, a map
gets a metre scale bar below it. What is drawn round the cells (the scale, the vehicle, the
title, the key, the scale bar) is one :class:`Decor`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence

import cv2
import numpy as np

from slopemap.core.layers import COST_FREE, COST_GRADED_MAX, COST_LETHAL, DTYPE, UNKNOWN_COST, is_known
from slopemap.core.params import LethalParams

#: BGR colours.
LETHAL_BGR = (40, 30, 210)
VEGETATION_BGR = (203, 182, 255)
UNKNOWN_BGR = (92, 72, 58)
UNKNOWN_ALT_BGR = (108, 86, 70)
VEHICLE_BGR = (230, 140, 20)
FLAT_GREY = 240
LETHAL_GREY = 70
CANOPY_BGR = (90, 170, 60)

_UNKNOWN_U8 = 255


def colour_cells(layers: Mapping[str, np.ndarray], *, lethal_slope_deg: float = LethalParams.lethal_slope_deg,
                 canopy_tint: bool = False) -> np.ndarray:
    """One BGR pixel per cell, ``(rows, cols, 3)``, in array orientation (row 0 first).

    Layers used (all optional but one of ``slope`` / ``lethal``): ``slope`` (float rad, NaN
    unknown), ``lethal`` (uint8 0/1, 255 unknown), ``vegetation`` (uint8, 1 = removed as
    vegetation, 255 unknown). A cell is unknown when its slope is NaN, or, with no slope layer,
    when its lethal value is 255. With ``canopy_tint`` the ``vegetation`` layer is read as
    "canopy present" (the truth's meaning) and shown as a green tint instead of pink.
    """
    slope = layers.get("slope")
    lethal = layers.get("lethal")
    veg = layers.get("vegetation")
    ref = slope if slope is not None else lethal
    if ref is None:
        raise ValueError("layers must hold 'slope' or 'lethal'")
    rows, cols = ref.shape[:2]
    img = np.empty((rows, cols, 3), dtype=np.uint8)
    if slope is not None:
        img[...] = _ramp(np.nan_to_num(np.asarray(slope, dtype=np.float32), nan=0.0) / math.radians(lethal_slope_deg))
        unknown = ~np.isfinite(slope)
    else:
        img[...] = FLAT_GREY
        unknown = np.asarray(lethal) == _UNKNOWN_U8
    if veg is not None:
        v = np.asarray(veg) == 1
        if canopy_tint:
            img[v] = (0.6 * img[v] + 0.4 * np.array(CANOPY_BGR)).astype(np.uint8)
        else:
            img[v & ~unknown] = VEGETATION_BGR
    if lethal is not None:
        img[(np.asarray(lethal) == 1) & ~unknown] = LETHAL_BGR
    _paint_unknown(img, unknown)
    return img


def _paint_unknown(img: np.ndarray, unknown: np.ndarray) -> None:
    """The unknown cells of ``img`` (one pixel per cell) as the checker."""
    rows, cols = unknown.shape
    yy, xx = np.mgrid[0:rows, 0:cols]
    checker = ((yy // 2 + xx // 2) % 2).astype(bool)
    img[unknown & ~checker] = UNKNOWN_BGR
    img[unknown & checker] = UNKNOWN_ALT_BGR


def _ramp(frac: np.ndarray) -> np.ndarray:
    """Grey from :data:`FLAT_GREY` (0) to :data:`LETHAL_GREY` (1), ``(..., 3)`` uint8."""
    grey = np.rint(FLAT_GREY - (FLAT_GREY - LETHAL_GREY) * np.clip(frac, 0.0, 1.0)).astype(np.uint8)
    return np.repeat(grey[..., None], 3, axis=-1)


def colour_cost(cost: np.ndarray) -> np.ndarray:
    """One BGR pixel per cell of a ``cost`` layer (int8 OccupancyGrid), in array orientation.

    0 free is light grey, graded 1..99 darken towards :data:`LETHAL_GREY`, 100 lethal is red;
    -1 unknown, and any value a cost cannot take, is the unknown checker (unknown is never free).
    """
    c = np.asarray(cost).astype(np.int16)
    img = _ramp((c - COST_FREE) / COST_GRADED_MAX)
    img[c == COST_LETHAL] = LETHAL_BGR
    _paint_unknown(img, (c == UNKNOWN_COST) | (c < COST_FREE) | (c > COST_LETHAL))
    return img


def colour_values(name: str, values: np.ndarray) -> tuple[np.ndarray, tuple[float, float] | None]:
    """``(BGR cells, (lo, hi))`` of any layer as a grey ramp: its smallest known value light, its
    largest dark; unknown cells (NaN, or the layer's unknown value) as the checker. ``(lo, hi)``
    is None when no cell is known."""
    v = np.asarray(values)
    known = is_known(name, v) if name in DTYPE else np.isfinite(v.astype(np.float64))
    known &= np.isfinite(v.astype(np.float64))
    f = np.where(known, v.astype(np.float64), 0.0)
    span = None
    if known.any():
        lo, hi = float(f[known].min()), float(f[known].max())
        span = (lo, hi)
        frac = (f - lo) / (hi - lo) if hi > lo else np.zeros_like(f)
    else:
        frac = np.zeros_like(f)
    img = _ramp(frac)
    _paint_unknown(img, ~known)
    return img, span


def _check_scale(scale: int) -> None:
    if not (isinstance(scale, (int, np.integer)) and scale >= 1):
        raise ValueError(f"scale must be an integer >= 1, got {scale!r}")


@dataclasses.dataclass(frozen=True)
class Decor:
    """What :func:`render_map` and :func:`render_layer` draw round a map's cells.

    Attributes:
        scale: pixels per cell side (integer >= 1).
        title: text in a strip above the map.
        legend: add a colour key strip below the map.
        vehicle_rc: the vehicle's ``(row, col)`` in the array (fractional allowed, see
            :func:`vehicle_cell`); drawn as a ring, with a heading tick when ``vehicle_yaw_rad``
            is given (ENU, from +x).
        vehicle_yaw_rad: the vehicle's heading, rad.
        resolution_m: the cell size, m; when given, a metre scale bar strip goes below the map.
        key_extra: more ``(label, BGR)`` entries for the key, after the map's own (what a caller
            drew over the cells, e.g. obstacles).
    """

    scale: int = 4
    title: str | None = None
    legend: bool = False
    vehicle_rc: tuple[float, float] | None = None
    vehicle_yaw_rad: float | None = None
    resolution_m: float | None = None
    key_extra: tuple[tuple[str, tuple[int, int, int]], ...] = ()

    def __post_init__(self) -> None:
        _check_scale(self.scale)


def render_map(layers: Mapping[str, np.ndarray], decor: Decor = Decor(), *,
               lethal_slope_deg: float = LethalParams.lethal_slope_deg, canopy_tint: bool = False) -> np.ndarray:
    """Render a map window as a BGR image ``(rows * scale [+ strips], cols * scale, 3)`` uint8.

    Args:
        layers: layer name -> array, see :func:`colour_cells`.
        decor: the scale, the vehicle marker, the title, key and scale bar strips.
        lethal_slope_deg: slope drawn darkest, deg.
        canopy_tint: read ``vegetation`` as canopy presence (for truth layers).
    """
    cells = colour_cells(layers, lethal_slope_deg=lethal_slope_deg, canopy_tint=canopy_tint)
    key = legend_strip(cells.shape[1] * decor.scale, canopy_tint=canopy_tint, lethal_slope_deg=lethal_slope_deg,
                       extra=decor.key_extra) if decor.legend else None
    return _compose(cells, decor, key)


def render_layer(name: str, values: np.ndarray, decor: Decor = Decor()) -> np.ndarray:
    """Render one layer that :func:`render_map` cannot (it needs ``slope`` or ``lethal``).

    ``cost`` in :func:`colour_cost`'s colours; any other layer as :func:`colour_values`' grey
    ramp, its value range put before the title (a grey alone does not say what it measures).
    ``decor`` is :func:`render_map`'s.
    """
    title, scale = decor.title, decor.scale
    if name == "cost":
        cells = colour_cost(values)
        items = [("free", (FLAT_GREY,) * 3), ("graded", ((FLAT_GREY + LETHAL_GREY) // 2,) * 3),
                 ("lethal", LETHAL_BGR), ("unknown", UNKNOWN_BGR)]
    else:
        cells, span = colour_values(name, values)
        lo, hi = span if span is not None else (math.nan, math.nan)
        rng = "no known cells" if span is None else f"{lo:.4g} (light) .. {hi:.4g} (dark)"
        # The range first: it is what says what the greys mean.
        title = f"{name} {rng}; {title}" if title else f"{name} {rng}"
        items = ([(f"{lo:.4g}", (FLAT_GREY,) * 3), (f"{hi:.4g}", (LETHAL_GREY,) * 3)] if span is not None
                 else []) + [("unknown", UNKNOWN_BGR)]
    key = _key_strip(items + list(decor.key_extra), cells.shape[1] * scale) if decor.legend else None
    return _compose(cells, dataclasses.replace(decor, title=title), key)


def _compose(cells: np.ndarray, decor: Decor, key: np.ndarray | None) -> np.ndarray:
    """Cells (array orientation) to the image: north up, scaled, the vehicle, then the strips (the
    title above; the scale bar, then ``key`` when given, below)."""
    scale, vehicle_rc, vehicle_yaw_rad = decor.scale, decor.vehicle_rc, decor.vehicle_yaw_rad
    rows, cols = cells.shape[:2]
    img = np.ascontiguousarray(np.flipud(cells))  # row 0 (min y) at the bottom: north up
    if scale > 1:
        img = cv2.resize(img, (cols * scale, rows * scale), interpolation=cv2.INTER_NEAREST)
    if vehicle_rc is not None:
        r, c = vehicle_rc
        px = int(round((c + 0.5) * scale))
        py = int(round((rows - 1 - r + 0.5) * scale))
        radius = max(3, 2 * scale)
        cv2.circle(img, (px, py), radius, VEHICLE_BGR, max(1, scale // 2), cv2.LINE_AA)
        if vehicle_yaw_rad is not None:
            tip = (int(round(px + 2.5 * radius * math.cos(vehicle_yaw_rad))),
                   int(round(py - 2.5 * radius * math.sin(vehicle_yaw_rad))))
            cv2.line(img, (px, py), tip, VEHICLE_BGR, max(1, scale // 2), cv2.LINE_AA)
    parts = []
    if decor.title:
        parts.append(_text_strip(decor.title, img.shape[1]))
    parts.append(img)
    if decor.resolution_m is not None:
        parts.append(scale_bar_strip(img.shape[1], decor.resolution_m, scale))
    if key is not None:
        parts.append(key)
    return np.vstack(parts) if len(parts) > 1 else img


def scale_bar_length_m(width_m: float) -> float:
    """The scale bar's length for a map ``width_m`` wide: the largest 1, 2 or 5 x 10^k m that is
    at most a third of the width (a round number reads at a glance; a third leaves room for its label)."""
    if not (math.isfinite(width_m) and width_m > 0):
        raise ValueError(f"width_m must be a finite number > 0, got {width_m!r}")
    limit = width_m / 3
    k = math.floor(math.log10(limit))
    for m in (5, 2, 1):
        if m * 10.0 ** k <= limit * (1 + 1e-9):
            return m * 10.0 ** k
    return 10.0 ** k  # reached only through rounding: 1 x 10^k <= limit by the choice of k


def scale_bar_strip(width: int, resolution_m: float, scale: int, height: int = 22) -> np.ndarray:
    """A strip ``width`` px wide with a black bar of :func:`scale_bar_length_m` and its label, for a
    map of cells ``resolution_m`` m drawn ``scale`` px each. The bar starts at x = 8 and is exactly
    ``length / resolution_m * scale`` px long (rounded), rows 9..13, with end ticks over rows 5..16."""
    if not (math.isfinite(resolution_m) and resolution_m > 0):
        raise ValueError(f"resolution_m must be a finite number > 0, got {resolution_m!r}")
    strip = np.full((height, width, 3), 255, dtype=np.uint8)
    length_m = scale_bar_length_m(width / scale * resolution_m)
    px = max(1, int(round(length_m / resolution_m * scale)))
    x0, x1 = 8, 8 + px - 1
    strip[9:14, x0:x1 + 1] = 0
    strip[5:17, x0] = 0
    strip[5:17, x1] = 0
    label = f"{length_m:g} m"
    cv2.putText(strip, label, (x1 + 6, height - 7), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    return strip


def _text_strip(text: str, width: int, height: int = 22) -> np.ndarray:
    strip = np.full((height, width, 3), 255, dtype=np.uint8)
    # A long title on a narrow map (a value range, a key, an age) shrinks to fit rather than lose
    # its end, down to the smallest size that still reads; past that its end is cut.
    size = 0.45
    while size > 0.3 and cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, size, 1)[0][0] > width - 8:
        size = round(size - 0.025, 3)
    cv2.putText(strip, text, (4, height - 7), cv2.FONT_HERSHEY_SIMPLEX, size, (0, 0, 0), 1, cv2.LINE_AA)
    return strip


def slope_key(lethal_slope_deg: float = LethalParams.lethal_slope_deg) -> list[tuple[str, tuple[int, int, int]]]:
    """The slope ramp's key: swatches at 0 deg and every round step (1, 2 or 5 x 10^k deg, at most a
    third of the threshold) below ``lethal_slope_deg``, each the ramp's grey at that slope, then
    lethal with its threshold. The last grey is labelled "steep", the first "flat"."""
    step = scale_bar_length_m(lethal_slope_deg)  # the same round-number rule as the scale bar
    values = [k * step for k in range(int(lethal_slope_deg / step) + 1) if k * step < lethal_slope_deg - 1e-9]
    items = []
    for i, deg in enumerate(values):
        grey = int(_ramp(np.array(deg / lethal_slope_deg))[0])
        name = "flat " if i == 0 else ("steep " if i == len(values) - 1 else "")
        items.append((f"{name}{deg:g} deg", (grey,) * 3))
    items.append((f"lethal > {lethal_slope_deg:g} deg", LETHAL_BGR))
    return items


def legend_strip(width: int, *, canopy_tint: bool = False, lethal_slope_deg: float = LethalParams.lethal_slope_deg,
                 extra: Sequence[tuple[str, tuple[int, int, int]]] = (), height: int = 22) -> np.ndarray:
    """A colour key: the slope greys with their degrees and lethal (:func:`slope_key`), vegetation
    (or canopy), unknown, then ``extra`` entries; on as many rows as it needs."""
    items = [*slope_key(lethal_slope_deg),
             ("canopy" if canopy_tint else "vegetation", CANOPY_BGR if canopy_tint else VEGETATION_BGR),
             ("unknown", UNKNOWN_BGR), *extra]
    return _key_strip(items, width, height)


_KEY_FONT = (cv2.FONT_HERSHEY_SIMPLEX, 0.4, 1)


def _key_strip(items: Sequence[tuple[str, tuple[int, ...]]], width: int, height: int = 22) -> np.ndarray:
    """Swatches with labels, left to right, on as many rows of ``height`` px as they take (an entry
    wider than ``width`` alone on its row is cut)."""
    placed: list[list[tuple[int, str, tuple[int, ...]]]] = [[]]
    x = 4
    for label, colour in items:
        w = 16 + cv2.getTextSize(label, *_KEY_FONT)[0][0] + 12
        if x > 4 and x + w > width:
            placed.append([])
            x = 4
        placed[-1].append((x, label, colour))
        x += w
    strip = np.full((height * len(placed), width, 3), 255, dtype=np.uint8)
    for row, entries in enumerate(placed):
        y0 = row * height
        for x, label, colour in entries:
            cv2.rectangle(strip, (x, y0 + 5), (x + 12, y0 + height - 6), tuple(int(v) for v in colour), -1)
            cv2.rectangle(strip, (x, y0 + 5), (x + 12, y0 + height - 6), (0, 0, 0), 1)
            cv2.putText(strip, label, (x + 16, y0 + height - 7), _KEY_FONT[0], _KEY_FONT[1], (0, 0, 0), _KEY_FONT[2],
                        cv2.LINE_AA)
    return strip


def side_by_side(map_layers: Mapping[str, np.ndarray], truth_layers: Mapping[str, np.ndarray], *,
                 lethal_slope_deg: float = LethalParams.lethal_slope_deg, scale: int = 3,
                 vehicle_rc: tuple[float, float] | None = None,
                 titles: tuple[str, str] = ("map", "truth"), gap_px: int = 6) -> np.ndarray:
    """The map (paper colours) beside the truth on the same lattice (canopy tinted green)."""
    left = render_map(map_layers, Decor(scale=scale, title=titles[0], legend=True, vehicle_rc=vehicle_rc),
                      lethal_slope_deg=lethal_slope_deg)
    right = render_map(truth_layers, Decor(scale=scale, title=titles[1], legend=True, vehicle_rc=vehicle_rc),
                       lethal_slope_deg=lethal_slope_deg, canopy_tint=True)
    return hstack_panels([left, right], gap_px)


def hstack_panels(panels: Sequence[np.ndarray], gap_px: int = 6) -> np.ndarray:
    """uint8 ``(H, W, 3)`` images side by side, top-aligned on white, ``gap_px`` white between."""
    h = max(p.shape[0] for p in panels)
    gap = np.full((h, gap_px, 3), 255, np.uint8)
    row: list[np.ndarray] = []
    for p in panels:
        row += [np.vstack([p, np.full((h - p.shape[0], p.shape[1], 3), 255, np.uint8)]), gap]
    return np.hstack(row[:-1])


def vehicle_cell(position_xy: tuple[float, float], origin_xy: tuple[float, float],
                 resolution_m: float) -> tuple[float, float]:
    """The ``(row, col)`` of a map-frame position (m) in an array whose cell ``[0, 0]`` has its lower
    left corner at ``origin_xy`` (m): fractional, cell centres at whole numbers, as ``vehicle_rc`` wants."""
    return ((position_xy[1] - origin_xy[1]) / resolution_m - 0.5, (position_xy[0] - origin_xy[0]) / resolution_m - 0.5)


def write_png(path: str, image: np.ndarray) -> None:
    """Write a BGR (or grey) uint8 image as PNG; ``OSError`` when it cannot be written."""
    if image.dtype != np.uint8:
        raise ValueError(f"image must be uint8, got {image.dtype}")
    if not cv2.imwrite(str(path), image):
        raise OSError(f"could not write PNG to {path}")
