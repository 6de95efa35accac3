"""What the page needs to draw and explain the map, taken from the Python side so the page never
re-invents it: the colours of :mod:`slopemap.render` and the layers' dtypes, units and unknown values.

Everything here is JSON-ready (the page gets it once, in its hello message). Colours are RGB
(the page's order); render's constants are BGR (OpenCV's), converted here.
"""

from __future__ import annotations

import math

from slopemap import render
from slopemap.core import layers as L

#: dtype name -> the frame's dtype code (see :mod:`slopemap.view.frames`).
DTYPE_CODES = {"float32": 0, "uint8": 1, "int8": 2, "uint16": 3}

#: layer -> (unit shown, one-line meaning). Every layer of the contract, in ``layers.ALL`` order.
UNITS: dict[str, tuple[str, str]] = {
    L.SLOPE: ("rad", "fused slope"),
    L.SLOPE_DIR: ("rad", "azimuth of steepest ascent, from +x counter-clockwise"),
    L.SLOPE_VAR: ("", "variance of the fused slope"),
    L.SLOPE_DIR_VAR: ("", "variance of the fused direction"),
    L.ROUGHNESS: ("0..1", "fused roughness"),
    L.ROUGHNESS_VAR: ("", "variance of the fused roughness"),
    L.ROUGHNESS_GRAD: ("1/m", "gradient of the roughness"),
    L.HEIGHT: ("m", "height of the latest scan"),
    L.LETHAL: ("0/1", "lethal slope"),
    L.VEGETATION: ("0/1", "candidate slope removed as vegetation"),
    L.COST: ("-1..100", "OccupancyGrid cost: -1 unknown, 0 free, 100 lethal"),
    L.HEADINGS_BLOCKED: ("bitmask", "bit k set: heading 2 pi k / N blocked"),
    L.SPEED_LIMIT: ("m/s", "speed limit, 0 on lethal"),
    L.OBSTACLE: ("0/1", "something taller than the obstacle height stands here"),
}

#: What the layer switcher offers, in order: (choice, layers it draws from). ``slope`` is the
#: paper's picture (render_map: slope grey, lethal red, vegetation pink).
CHOICES: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("slope", (L.SLOPE, L.LETHAL, L.VEGETATION)),
    ("lethal", (L.LETHAL,)),
    ("cost", (L.COST,)),
    ("vegetation", (L.VEGETATION,)),
    ("roughness", (L.ROUGHNESS,)),
    ("speed_limit", (L.SPEED_LIMIT,)),
    ("headings", (L.HEADINGS_BLOCKED,)),
)


def _rgb(bgr: tuple[int, int, int]) -> list[int]:
    return [int(bgr[2]), int(bgr[1]), int(bgr[0])]


def palette(lethal_slope_deg: float) -> dict:
    """The colour tables of :mod:`slopemap.render.maps`, RGB 0..255, and the numbers their ramps use.

    ``grey(frac) = round(flat_grey - (flat_grey - lethal_grey) * clip(frac, 0, 1))``, as
    ``render.maps._ramp``; slope's ``frac`` is ``slope / lethal_slope_rad``, cost's is
    ``cost / cost_graded_max``; grey-ramp layers run from their smallest known value (light) to
    their largest (dark), as :func:`slopemap.render.colour_values`.
    """
    return {
        "flat_grey": int(render.FLAT_GREY),
        "lethal_grey": int(render.LETHAL_GREY),
        "lethal": _rgb(render.LETHAL_BGR),
        "vegetation": _rgb(render.VEGETATION_BGR),
        "unknown": _rgb(render.UNKNOWN_BGR),
        "unknown_alt": _rgb(render.UNKNOWN_ALT_BGR),
        "vehicle": _rgb(render.VEHICLE_BGR),
        "lethal_slope_rad": math.radians(lethal_slope_deg),
        "cost_free": L.COST_FREE,
        "cost_lethal": L.COST_LETHAL,
        "cost_graded_max": L.COST_GRADED_MAX,
    }


def layer_table() -> list[dict]:
    """Every layer: name, frame dtype code, unit, meaning and unknown value (None for NaN)."""
    out = []
    for name in L.ALL:
        unknown = L.unknown_value(name)
        unit, meaning = UNITS[name]
        out.append({"name": name, "dtype": DTYPE_CODES[L.DTYPE[name].name], "unit": unit, "meaning": meaning,
                    "unknown": None if isinstance(unknown, float) and math.isnan(unknown) else int(unknown)})
    return out


def hello(lethal_slope_deg: float, *, stale_after_s: float, track_s: float, max_rate_hz: float) -> dict:
    """The first message a page gets: how to decode frames and draw them."""
    return {"type": "hello", "palette": palette(lethal_slope_deg), "layers": layer_table(),
            "choices": [{"name": n, "layers": list(ls)} for n, ls in CHOICES],
            "stale_after_s": stale_after_s, "track_s": track_s, "max_rate_hz": max_rate_hz}
