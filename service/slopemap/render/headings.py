"""``headings_blocked`` as a picture: on the slope map, a rose of the allowed headings every few cells."""

from __future__ import annotations

import math
from collections.abc import Mapping

import cv2
import numpy as np

from slopemap.core.layers import HEADINGS_BLOCKED, UNKNOWN_U16
from slopemap.render.maps import Decor, _text_strip, legend_strip, render_map
from slopemap.core.params import LethalParams

ALLOWED_BGR = (60, 150, 20)
BLOCKED_BGR = (40, 30, 210)
#: The dark edge round each blocked spoke, so that it stays visible on lethal red (the same red).
BLOCKED_EDGE_BGR = (20, 20, 20)
ROSES_KEY = (("allowed heading", ALLOWED_BGR), ("blocked heading (dark edge)", BLOCKED_BGR))


def roses_title(title: str | None, roses: int) -> str:
    """The title of a roses picture that says what it shows: the allowed and blocked headings, or,
    with no rose drawn (no cell of known headings: a stale or empty map), that none is."""
    what = ("allowed headings (green), blocked (red)" if roses else
            "no headings drawn: no cell has known headings (a stale or empty map)")
    return f"{title}: {what}" if title else what


def render_heading_roses(layers: Mapping[str, np.ndarray], heading_bins: int, decor: Decor = Decor(legend=True), *,
                         lethal_slope_deg: float = LethalParams.lethal_slope_deg, every_cells: int = 8) -> np.ndarray:
    """The slope map (:func:`render_map`) with, every ``every_cells`` cells, a rose of spokes: a long
    green spoke along each allowed heading, a short red one with a dark edge along each blocked
    heading (visible on lethal red). The title says what is drawn (:func:`roses_title`), and the key
    (with ``legend``, when a rose is drawn) gives the spokes' colours after the map's.

    Args:
        layers: layer name -> ``(rows, cols)`` array; needs ``headings_blocked`` (uint16, bit k =
            heading 2 pi k / ``heading_bins`` blocked, 0xFFFF unknown) and the slope layers
            :func:`render_map` uses.
        heading_bins: N, the number of heading bins (<= 16).
        decor: its ``scale``, ``title`` (before what the picture shows), ``legend`` (the map's
            key and the spokes') and ``resolution_m`` (a metre scale bar); no vehicle is drawn.
        lethal_slope_deg: slope drawn darkest, deg.
        every_cells: distance between two roses, cells; unknown cells get none.

    Returns:
        A BGR uint8 image, north up (headings from +x, east, counter-clockwise).
    """
    if not 1 <= heading_bins <= 16:
        raise ValueError(f"heading_bins must be in [1, 16], got {heading_bins}")
    if every_cells < 1:
        raise ValueError(f"every_cells must be >= 1, got {every_cells}")
    blocked = np.asarray(layers[HEADINGS_BLOCKED])
    # The strips of render_map go below the map, so the map's pixels start at row 0 for the roses.
    scale = decor.scale
    img = render_map(layers, Decor(scale=scale, resolution_m=decor.resolution_m), lethal_slope_deg=lethal_slope_deg)
    rows, _ = blocked.shape
    roses = 0
    length = 0.45 * every_cells * scale
    half = every_cells // 2
    psi = 2.0 * np.pi * np.arange(heading_bins) / heading_bins
    for row in range(half, rows, every_cells):
        for col in range(half, blocked.shape[1], every_cells):  # a few hundred roses: a loop for drawing only
            bits = int(blocked[row, col])
            if bits == UNKNOWN_U16:
                continue
            roses += 1
            cx, cy = (col + 0.5) * scale, (rows - 1 - row + 0.5) * scale
            centre = (int(round(cx)), int(round(cy)))
            for k in range(heading_bins):
                is_blocked = bits >> k & 1
                reach = length * (0.35 if is_blocked else 1.0)
                tip = (int(round(cx + reach * math.cos(psi[k]))), int(round(cy - reach * math.sin(psi[k]))))
                if is_blocked:
                    cv2.line(img, centre, tip, BLOCKED_EDGE_BGR, 3, cv2.LINE_AA)
                cv2.line(img, centre, tip, BLOCKED_BGR if is_blocked else ALLOWED_BGR, 1, cv2.LINE_AA)
    parts = [_text_strip(roses_title(decor.title, roses), img.shape[1]), img]
    if decor.legend and roses:
        parts.append(legend_strip(img.shape[1], lethal_slope_deg=lethal_slope_deg, extra=ROSES_KEY))
    return np.vstack(parts)
