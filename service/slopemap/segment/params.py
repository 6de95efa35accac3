"""Parameters of the ground segmentation of raw clouds: a frozen dataclass, validated on construction.

Like the core's parameters, a plain dataclass that the service's config model can embed (pydantic
rejects unknown keys through ``__pydantic_config__``). Every range error is a ``ValueError``
naming the field. The Patchwork++ defaults are the binding's own but for five, tuned on the
simulator's vegetated berms and street with objects (``slopemap bench segmentation``): patches a
quarter the size in the near zone only (``rings_per_zone``, ``sectors_per_zone``; farther out a
sparser scan would leave finer patches with one ring each), fewer points needed per patch
(``num_min_pts``), a wider plane band (``th_dist_m``), steeper planes allowed
(``uprightness_thr``) and no elevation test in the inner rings (``rings_of_interest``): steep
ground under vegetation was left non-ground, and the refinement
(:mod:`slopemap.segment.refine`) now takes off the roofs the elevation test was there to catch.
``enable_rnr`` stays off (it needs intensities, which a cloud of xyz does not carry).
"""

from __future__ import annotations

import dataclasses
import math

from slopemap.segment.height import MAX_CELLS

#: Segmentation methods :func:`slopemap.segment.make_segmenter` knows.
METHODS = ("patchworkpp",)
#: Patchwork++'s concentric zones (its binding fixes four).
ZONES = 4

_FORBID = {"extra": "forbid"}


def _check(name: str, ok: bool, value: object, requirement: str) -> None:
    if not ok:
        raise ValueError(f"{name} must be {requirement}, got {value!r}")


def _finite(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


@dataclasses.dataclass(frozen=True)
class SegmentationParams:
    """How raw clouds are split into ground and non-ground.

    Attributes:
        sensor_height_m: the sensor's height above the ground under it, m; None: the caller
            passes it per cloud (from the sensor's extrinsic).
        method: the segmenter: patchworkpp (the one there is).
        max_range_m: Patchwork++ considers points up to this horizontal range, m; farther ones are
            never ground.
        min_range_m: and from this range, m; nearer ones (the vehicle itself) are never ground.
        th_seeds_m: seed points are those within this height of the lowest points of a patch, m.
        th_dist_m: points within this distance of a patch's fitted plane are ground, m.
        uprightness_thr: least cosine between a ground plane's normal and z (0.5: 60 deg).
        num_iter: plane-fitting iterations per patch.
        num_lpr: lowest points per patch that make the initial seed height.
        num_min_pts: patches with fewer points are left non-ground.
        rings_per_zone: rings of each of Patchwork++'s four concentric zones (near to far).
        sectors_per_zone: sectors of each zone.
        rings_of_interest: the innermost rings where a patch well above the recent ground is not
            ground unless flat (Patchwork++'s elevation test); 0: none.
        adaptive_seed_selection_margin: in the innermost zone, points lower than this times the
            sensor height are dropped from the seeds (reflections below the ground), a factor.
        enable_rvpf: reflected-noise / vertical-plane filter of Patchwork++ (keeps walls out).
        enable_tgr: temporal ground revert: patches rejected by the flatness test that are as
            flat as recent ground are reverted to ground.
        height_cell_m: side of the coarse grid on which ground height is estimated for the
            heights above ground of non-ground points, m.
        height_fill_m: how far a cell without ground takes the ground height of its neighbours, m.
        obstacle_min_m: a non-ground point this high above the ground or higher is an obstacle, m.
        refine: refine the segmentation's labels (:mod:`slopemap.segment.refine`): take off
            elevated tops (car roofs) and trim object bases.
        refine_cell_m: side of the refinement grid, m.
        elevated_step_m: the largest height difference between two cells (within two cells of
            each other) that still links them as one ground, m.
        elevated_max_area_m2: the largest top standing on a step that is taken off, m^2.
        fragment_max_area_m2: a linked patch of ground this small or smaller is not ground when
            it lies more than ``elevated_step_m`` above the ground round it, m^2.
        base_tol_m: in a cell holding an obstacle point, ground points more than this above the
            cell's lowest ground point are an object's base, not ground, m.
    """

    __pydantic_config__ = _FORBID

    sensor_height_m: float | None = None
    method: str = "patchworkpp"
    max_range_m: float = 80.0
    min_range_m: float = 2.7
    th_seeds_m: float = 0.125
    th_dist_m: float = 0.25
    uprightness_thr: float = 0.5
    num_iter: int = 3
    num_lpr: int = 20
    num_min_pts: int = 3
    rings_per_zone: tuple[int, ...] = (4, 4, 4, 4)
    sectors_per_zone: tuple[int, ...] = (32, 32, 54, 32)
    rings_of_interest: int = 0
    adaptive_seed_selection_margin: float = -1.2
    enable_rvpf: bool = True
    enable_tgr: bool = True
    height_cell_m: float = 1.0
    height_fill_m: float = 4.0
    obstacle_min_m: float = 0.3
    refine: bool = True
    refine_cell_m: float = 0.3
    elevated_step_m: float = 0.5
    elevated_max_area_m2: float = 60.0
    fragment_max_area_m2: float = 1.0
    base_tol_m: float = 0.08

    def __post_init__(self) -> None:
        _check("sensor_height_m", self.sensor_height_m is None
               or (_finite(self.sensor_height_m) and 0 < self.sensor_height_m <= 20),
               self.sensor_height_m, "None or in (0, 20] m")
        _check("method", self.method in METHODS, self.method, f"one of {', '.join(METHODS)}")
        _check("min_range_m", _finite(self.min_range_m) and self.min_range_m >= 0,
               self.min_range_m, ">= 0 m")
        _check("max_range_m", _finite(self.max_range_m) and self.max_range_m > self.min_range_m,
               self.max_range_m, f"finite and > min_range_m ({self.min_range_m!r} m)")
        for name in ("th_seeds_m", "th_dist_m"):
            value = getattr(self, name)
            _check(name, _finite(value) and value > 0, value, "> 0 m")
        # Finer than 0.1 m the height grid of an 80 m range grows past a million cells.
        _check("height_cell_m", _finite(self.height_cell_m) and 0.1 <= self.height_cell_m <= 10,
               self.height_cell_m, "in [0.1, 10] m")
        _check("uprightness_thr", _finite(self.uprightness_thr) and 0 < self.uprightness_thr <= 1,
               self.uprightness_thr, "in (0, 1] (a cosine)")
        _check("num_iter", _int(self.num_iter) and 1 <= self.num_iter <= 100, self.num_iter,
               "an integer in [1, 100]")
        for name in ("num_lpr", "num_min_pts"):
            value = getattr(self, name)
            _check(name, _int(value) and value >= 1, value, "an integer >= 1")
        for name in ("rings_per_zone", "sectors_per_zone"):
            value = getattr(self, name)
            if isinstance(value, list):  # as TOML and JSON give it
                value = tuple(value)
                object.__setattr__(self, name, value)
            _check(name, isinstance(value, tuple) and len(value) == ZONES and all(_int(v) and 1 <= v <= 1000
                                                                                  for v in value),
                   value, f"{ZONES} integers in [1, 1000], near zone first")
        _check("rings_of_interest", _int(self.rings_of_interest) and 0 <= self.rings_of_interest <= sum(
            self.rings_per_zone) if isinstance(self.rings_per_zone, tuple) else False, self.rings_of_interest,
            "an integer from 0 to the rings of all zones")
        _check("adaptive_seed_selection_margin", _finite(self.adaptive_seed_selection_margin),
               self.adaptive_seed_selection_margin, "finite")
        for name in ("enable_rvpf", "enable_tgr", "refine"):
            _check(name, isinstance(getattr(self, name), bool), getattr(self, name), "true or false")
        _check("height_fill_m", _finite(self.height_fill_m) and self.height_fill_m >= 0,
               self.height_fill_m, ">= 0 m")
        _check("obstacle_min_m", _finite(self.obstacle_min_m) and self.obstacle_min_m >= 0,
               self.obstacle_min_m, ">= 0 m")
        _check("refine_cell_m", _finite(self.refine_cell_m) and 0.05 <= self.refine_cell_m <= 5,
               self.refine_cell_m, "in [0.05, 5] m")
        _check("elevated_step_m", _finite(self.elevated_step_m) and self.elevated_step_m > 0,
               self.elevated_step_m, "> 0 m")
        for name in ("elevated_max_area_m2", "fragment_max_area_m2", "base_tol_m"):
            value = getattr(self, name)
            _check(name, _finite(value) and value >= 0, value, ">= 0")
        # Ground comes from within max_range_m of the sensor: each grid spans its diameter.
        for name, on in (("height_cell_m", True), ("refine_cell_m", self.refine)):
            side = 2 * self.max_range_m / getattr(self, name) + 1
            _check(name, not on or side * side <= MAX_CELLS, getattr(self, name),
                   f"coarse enough that a grid across max_range_m ({self.max_range_m:g} m) each way has at "
                   f"most {MAX_CELLS} cells")
