"""Parameters of the ground segmentation of raw clouds: a frozen dataclass, validated on construction.

Like the core's parameters, a plain dataclass that the service's config model can embed (pydantic
rejects unknown keys through ``__pydantic_config__``), each field described in its metadata
(:func:`slopemap.core.fields.param`) and checked by the core's helpers: every range error is a
:class:`~slopemap.core.fields.ParamError` naming the field.

The Patchwork++ defaults are the binding's own but for five, tuned on the simulator's vegetated
berms and street with objects (``slopemap bench segmentation``): patches a quarter the size in the
near zone only (``rings_per_zone``, ``sectors_per_zone``; farther out a sparser scan would leave
finer patches with one ring each), fewer points needed per patch (``num_min_pts``), a wider plane
band (``th_dist_m``), steeper planes allowed (``uprightness_thr``) and no elevation test in the
inner rings (``rings_of_interest``): steep ground under vegetation was left non-ground, and the
refinement (:mod:`slopemap.segment.refine`) now takes off the roofs the elevation test was there to
catch. ``enable_rnr`` stays off (it needs intensities, which a cloud of xyz does not carry).
"""

from __future__ import annotations

import dataclasses

from slopemap.core.fields import check, finite, integer, param
from slopemap.segment.height import MAX_CELLS

#: Segmentation methods :func:`slopemap.segment.make_segmenter` knows.
METHODS = ("patchworkpp",)
#: Patchwork++'s concentric zones (its binding fixes four).
ZONES = 4

_FORBID = {"extra": "forbid"}


@dataclasses.dataclass(frozen=True)
class SegmentationParams:
    """How raw clouds are split into ground and non-ground."""

    __pydantic_config__ = _FORBID

    sensor_height_m: float | None = param(None, "the sensor's height above the ground under it, m",
                                          unset="the caller passes it per cloud (from the sensor's extrinsic)")
    method: str = param("patchworkpp", "the segmenter: patchworkpp (the one there is).")
    max_range_m: float = param(80.0, "Patchwork++ considers points up to this horizontal range, m; farther ones "
                               "are never ground.")
    min_range_m: float = param(2.7, "and from this range, m; nearer ones (the vehicle itself) are never ground.")
    th_seeds_m: float = param(0.125, "seed points are those within this height of the lowest points of a patch, m.")
    th_dist_m: float = param(0.25, "points within this distance of a patch's fitted plane are ground, m.")
    uprightness_thr: float = param(0.5, "least cosine between a ground plane's normal and z (0.5: 60 deg).")
    num_iter: int = param(3, "plane-fitting iterations per patch.")
    num_lpr: int = param(20, "lowest points per patch that make the initial seed height.")
    num_min_pts: int = param(3, "patches with fewer points are left non-ground.")
    rings_per_zone: tuple[int, ...] = param((4, 4, 4, 4), "rings of each of Patchwork++'s four concentric zones "
                                            "(near to far).")
    sectors_per_zone: tuple[int, ...] = param((32, 32, 54, 32), "sectors of each zone.")
    rings_of_interest: int = param(0, "the innermost rings where a patch well above the recent ground is not "
                                   "ground unless flat (Patchwork++'s elevation test); 0: none.")
    adaptive_seed_selection_margin: float = param(-1.2, "in the innermost zone, points lower than this times the "
                                                  "sensor height are dropped from the seeds (reflections below the "
                                                  "ground), a factor.")
    enable_rvpf: bool = param(True, "reflected-noise / vertical-plane filter of Patchwork++ (keeps walls out).")
    enable_tgr: bool = param(True, "temporal ground revert: patches rejected by the flatness test that are as "
                             "flat as recent ground are reverted to ground.")
    height_cell_m: float = param(1.0, "side of the coarse grid on which ground height is estimated for the "
                                 "heights above ground of non-ground points, m.")
    height_fill_m: float = param(4.0, "how far a cell without ground takes the ground height of its neighbours, m.")
    obstacle_min_m: float = param(0.3, "a non-ground point this high above the ground or higher is an obstacle, m.")
    obstacle_max_m: float = param(2.5, "and this high or lower: above it (a canopy, branches, wires, a bridge) "
                                  "a point is overhead, no obstacle to a vehicle that passes under it, and "
                                  "hides no ground, m; the vehicle's height with a margin.")
    gravity_aligned: bool = param(True, "segment in the sensor's frame levelled by its extrinsic and the pose's "
                                  "roll and pitch (a tilted mount, a vehicle on a slope); false: as the sensor "
                                  "is mounted.")
    refine: bool = param(True, "refine the segmentation's labels (slopemap.segment.refine): take off elevated "
                         "tops (car roofs) and trim object bases.")
    refine_cell_m: float = param(0.3, "side of the refinement grid, m.")
    elevated_step_m: float = param(0.5, "the largest height difference between two cells (within two cells of "
                                   "each other) that still links them as one ground, m.")
    elevated_max_area_m2: float = param(60.0, "the largest top standing on a step that is taken off, m^2.")
    fragment_max_area_m2: float = param(1.0, "a linked patch of ground this small or smaller is not ground when "
                                        "it lies more than elevated_step_m above the ground round it, m^2.")
    base_tol_m: float = param(0.08, "in a cell holding an obstacle point, ground points more than this above the "
                              "cell's lowest ground point are an object's base, not ground, m.")

    def __post_init__(self) -> None:
        check("sensor_height_m", self.sensor_height_m is None
              or (finite(self.sensor_height_m) and 0 < self.sensor_height_m <= 20),
              self.sensor_height_m, "None or in (0, 20] m")
        check("method", self.method in METHODS, self.method, f"one of {', '.join(METHODS)}")
        check("min_range_m", finite(self.min_range_m) and self.min_range_m >= 0, self.min_range_m, ">= 0 m")
        check("max_range_m", finite(self.max_range_m) and self.max_range_m > self.min_range_m,
              self.max_range_m, f"finite and > min_range_m ({self.min_range_m!r} m)")
        for name in ("th_seeds_m", "th_dist_m"):
            value = getattr(self, name)
            check(name, finite(value) and value > 0, value, "> 0 m")
        # Finer than 0.1 m the height grid of an 80 m range grows past a million cells.
        check("height_cell_m", finite(self.height_cell_m) and 0.1 <= self.height_cell_m <= 10,
              self.height_cell_m, "in [0.1, 10] m")
        check("uprightness_thr", finite(self.uprightness_thr) and 0 < self.uprightness_thr <= 1,
              self.uprightness_thr, "in (0, 1] (a cosine)")
        check("num_iter", integer(self.num_iter) and 1 <= self.num_iter <= 100, self.num_iter,
              "an integer in [1, 100]")
        for name in ("num_lpr", "num_min_pts"):
            value = getattr(self, name)
            check(name, integer(value) and value >= 1, value, "an integer >= 1")
        for name in ("rings_per_zone", "sectors_per_zone"):
            value = getattr(self, name)
            if isinstance(value, list):  # as TOML and JSON give it
                value = tuple(value)
                object.__setattr__(self, name, value)
            check(name, isinstance(value, tuple) and len(value) == ZONES
                  and all(integer(v) and 1 <= v <= 1000 for v in value),
                  value, f"{ZONES} integers in [1, 1000], near zone first")
        check("rings_of_interest", integer(self.rings_of_interest)
              and 0 <= self.rings_of_interest <= sum(self.rings_per_zone), self.rings_of_interest,
              "an integer from 0 to the rings of all zones")
        check("adaptive_seed_selection_margin", finite(self.adaptive_seed_selection_margin),
              self.adaptive_seed_selection_margin, "finite")
        for name in ("enable_rvpf", "enable_tgr", "refine"):
            check(name, isinstance(getattr(self, name), bool), getattr(self, name), "true or false")
        check("height_fill_m", finite(self.height_fill_m) and self.height_fill_m >= 0,
              self.height_fill_m, ">= 0 m")
        check("obstacle_min_m", finite(self.obstacle_min_m) and self.obstacle_min_m >= 0,
              self.obstacle_min_m, ">= 0 m")
        check("obstacle_max_m", finite(self.obstacle_max_m) and self.obstacle_max_m > self.obstacle_min_m,
              self.obstacle_max_m, f"finite and > obstacle_min_m ({self.obstacle_min_m!r} m)")
        check("gravity_aligned", isinstance(self.gravity_aligned, bool), self.gravity_aligned, "true or false")
        check("refine_cell_m", finite(self.refine_cell_m) and 0.05 <= self.refine_cell_m <= 5,
              self.refine_cell_m, "in [0.05, 5] m")
        check("elevated_step_m", finite(self.elevated_step_m) and self.elevated_step_m > 0,
              self.elevated_step_m, "> 0 m")
        for name in ("elevated_max_area_m2", "fragment_max_area_m2", "base_tol_m"):
            value = getattr(self, name)
            check(name, finite(value) and value >= 0, value, ">= 0")
        # Ground comes from within max_range_m of the sensor: each grid spans its diameter.
        for name, on in (("height_cell_m", True), ("refine_cell_m", self.refine)):
            side = 2 * self.max_range_m / getattr(self, name) + 1
            check(name, not on or side * side <= MAX_CELLS, getattr(self, name),
                  f"coarse enough that a grid across max_range_m ({self.max_range_m:g} m) each way has at "
                  f"most {MAX_CELLS} cells")
