"""Parameters of the method: frozen dataclasses, validated on construction.

Plain dataclasses keep the core free of pydantic; the service's config model embeds them
(pydantic validates them field by field and rejects unknown keys through
``__pydantic_config__``). Every field carries its one-line description in its metadata
(:func:`~slopemap.core.fields.param`), which ``slopemap config`` prints; the longer reasons are
comments beside it. Every range error is a :class:`~slopemap.core.fields.ParamError` naming the
parameter. Defaults reproduce the paper (Ramsey et al., GVSETS 2022) unless stated.
"""

from __future__ import annotations

import dataclasses
import math

from slopemap.core.fields import check, finite, integer, number, param, table

_FORBID = {"extra": "forbid"}

#: Ways to fuse slope over time: see :attr:`FusionParams.slope_fusion`.
SLOPE_FUSIONS = ("vector", "paper")


@dataclasses.dataclass(frozen=True)
class GridParams:
    """The rolling window: N x N cells of ``resolution_m``, N = round(size_m / resolution_m)."""

    __pydantic_config__ = _FORBID

    resolution_m: float = param(0.3, "cell side, m (paper: 0.3).")
    size_m: float = param(50.0, "window side, m; the window is N x N cells, N = round(size_m / resolution_m).")
    # 128 keeps a 50 m window to 4-9 tiles a layer; every tile is one Zenoh put (~30 us), which is
    # what the end-to-end latency pays for.
    tile_size: int = param(128, "cells per side of a world-anchored output tile.")

    def __post_init__(self) -> None:
        check("resolution_m", finite(self.resolution_m) and 0.01 <= self.resolution_m <= 10.0,
              self.resolution_m, "in [0.01, 10] m")
        check("size_m", finite(self.size_m) and self.size_m > 0, self.size_m, "> 0 m")
        cells = round(self.size_m / self.resolution_m)
        check("size_m", 5 <= cells <= 8192, self.size_m, f"between 5 and 8192 cells of resolution_m ({cells} cells)")
        check("tile_size", integer(self.tile_size) and 8 <= self.tile_size <= 1024,
              self.tile_size, "an integer in [8, 1024]")

    @property
    def cells(self) -> int:
        """N, the window's side in cells."""
        return round(self.size_m / self.resolution_m)


@dataclasses.dataclass(frozen=True)
class InstantParams:
    """Per-cloud processing: binning, hole filling, smoothing."""

    __pydantic_config__ = _FORBID

    # The paper leaves it to the user; 2 m bridges the ring gaps of a 64-ring LiDAR out to about 15 m.
    hole_fill_max_m: float = param(2.0, "how far, m, to look left/right and up/down for a filled cell.")
    hole_fill_passes: int = param(2, "passes of the line fill (paper: 2); pass k sees pass k-1's fills.")
    min_points_per_cell: int = param(1, "a cell with fewer points stays empty.")
    # The masked mean at the edge of a hole is the plane's height at the centroid of the valid
    # neighbours, not at the cell, so on a slope those edge cells bend the next gradient. Measured on
    # a 20 deg plane: slope RMSE 0.90 -> 0.35 deg for 4 % less coverage.
    gradient_full_support: bool = param(True, "a cell's gradient is valid only if all nine smoothed inputs had "
                                        "all nine of their own inputs valid (extension; the paper is silent).")
    # Real sensors return wild points (multipath, rain, dust, retro-reflectors): one at z = 1e6 made a
    # 5 x 5 ring of 89.9 deg slope that fusion kept for good. Terrain has no cell above (or below)
    # everything within 0.6 m of it by half a metre; a wild return, or a small cluster of them, has.
    spike_max_m: float = param(0.5, "a cell higher, or lower, than every observed cell within two cells of it "
                               "(but the two of its own cluster) by more than this, m, is a wild return: a hole "
                               "for this cloud (extension; 0: off).")

    def __post_init__(self) -> None:
        check("hole_fill_max_m", finite(self.hole_fill_max_m) and self.hole_fill_max_m >= 0,
              self.hole_fill_max_m, ">= 0 m")
        check("hole_fill_passes", integer(self.hole_fill_passes) and 0 <= self.hole_fill_passes <= 8,
              self.hole_fill_passes, "an integer in [0, 8]")
        check("min_points_per_cell", integer(self.min_points_per_cell) and self.min_points_per_cell >= 1,
              self.min_points_per_cell, "an integer >= 1")
        check("spike_max_m", finite(self.spike_max_m) and self.spike_max_m >= 0, self.spike_max_m, ">= 0 m")


@dataclasses.dataclass(frozen=True)
class FusionParams:
    """The distance-weighted 1-D Kalman update (eqs. 4-10).

    v_new(d) = base + per_m * d + far_gain * max(0, d - far_start_m).
    """

    __pydantic_config__ = _FORBID

    variance_base: float = param(1.0, "constant term of v_new (paper: 1).")
    variance_per_m: float = param(0.1, "linear term, 1/m (paper: 0.1).")
    variance_far_gain: float = param(5.0, "extra slope past far_start_m, 1/m (paper: 5).")
    variance_far_start_m: float = param(20.0, "distance where the far term starts, m (paper: 20).")
    max_range_m: float = param(math.inf, "cells farther than this from the vehicle are not fused (inf: all).")
    process_noise: float = param(0.0, "added to every known cell's variances per update, so the map keeps "
                                 "adapting (extension; paper: 0, i.e. the gain decays as 1/n).")
    variance_floor: float = param(0.0, "lower bound on the fused variances (extension; paper: 0).")
    direction_min_slope_deg: float = param(0.0, "measurements flatter than this leave the direction untouched, "
                                           "since the azimuth of a flat patch is noise (extension; paper: 0; "
                                           'slope_fusion = "paper" only).')
    # The magnitude of a noisy gradient is biased upwards, and averaging magnitudes keeps that bias: on
    # flat ground with 2 cm height noise the paper's fusion reads 0.54 deg, the vector fusion 0.1 deg.
    slope_fusion: str = param("vector", '"paper" fuses magnitude and wrapped angle separately (eqs. 7-8); '
                              '"vector" fuses the gradient vector (dh/dx, dh/dy) with the same gains and variances '
                              "and takes magnitude and azimuth of the result.")

    def __post_init__(self) -> None:
        check("slope_fusion", self.slope_fusion in SLOPE_FUSIONS, self.slope_fusion,
              f"one of {', '.join(SLOPE_FUSIONS)}")
        check("variance_base", finite(self.variance_base) and self.variance_base > 0, self.variance_base, "> 0")
        for name in ("variance_per_m", "variance_far_gain", "variance_far_start_m", "process_noise",
                     "variance_floor"):
            value = getattr(self, name)
            check(name, finite(value) and value >= 0, value, ">= 0")
        check("max_range_m", number(self.max_range_m) and self.max_range_m > 0, self.max_range_m,
              "> 0 m (inf for no limit)")
        check("direction_min_slope_deg", finite(self.direction_min_slope_deg)
              and 0 <= self.direction_min_slope_deg < 90, self.direction_min_slope_deg, "in [0, 90) deg")


@dataclasses.dataclass(frozen=True)
class LethalParams:
    """Lethal-slope cost map and vegetation filter."""

    __pydantic_config__ = _FORBID

    lethal_slope_deg: float = param(16.7, "slopes steeper than this are lethal candidates (paper: 16.7 = atan 0.3).")
    roughness_grad_min_per_m: float = param(0.1, "a candidate whose |grad roughness| exceeds this, 1/m, and whose "
                                            "roughness gradient aligns with the slope is vegetation.")
    alignment_max_deg: float = param(45.0, "largest angle, deg, between grad roughness and the ascent direction "
                                     "that still counts as aligned.")
    vegetation_filter: bool = param(True, "switch for the vegetation heuristic.")
    vehicle_size_m: float = param(1.5, "side, m, of the square opening/closing kernel (about the vehicle).")
    graded_cost: bool = param(False, "grade non-lethal known cells 1..99 by slope / lethal_slope_deg instead of 0.")
    open_unknown_as_lethal: bool = param(True, "the opening counts cells without a slope as lethal, so a lethal "
                                         "edge against unseen ground (a crest whose far side is hidden) keeps its "
                                         "cells (extension; False: the paper's opening, which erodes them).")
    vegetation_rule: str = param("residual", '"paper": a candidate with a strong roughness gradient aligned with '
                                 'its ascent is vegetation; "residual" (extension): only if, besides, the slope left '
                                 "after taking out the vegetation's rise, |grad h - k grad r|, is not lethal.")
    vegetation_height_per_roughness_m: float = param(1.0, "k, the height of vegetation per unit of roughness, m "
                                                     "(the residual rule; calibrate it to the ground "
                                                     "segmentation's roughness).")
    vegetation_cost: int = param(50, "the cost, 1..99, of a candidate removed as vegetation, so a planner prefers "
                                 "firm ground but may still cross grass; 0: free, as in the paper.")

    def __post_init__(self) -> None:
        check("lethal_slope_deg", finite(self.lethal_slope_deg) and 0 < self.lethal_slope_deg < 90,
              self.lethal_slope_deg, "in (0, 90) deg")
        check("roughness_grad_min_per_m", finite(self.roughness_grad_min_per_m)
              and self.roughness_grad_min_per_m >= 0, self.roughness_grad_min_per_m, ">= 0 1/m")
        check("alignment_max_deg", finite(self.alignment_max_deg) and 0 <= self.alignment_max_deg <= 180,
              self.alignment_max_deg, "in [0, 180] deg")
        check("vehicle_size_m", finite(self.vehicle_size_m) and self.vehicle_size_m >= 0,
              self.vehicle_size_m, ">= 0 m")
        check("vegetation_rule", self.vegetation_rule in ("paper", "residual"), self.vegetation_rule,
              "'paper' or 'residual'")
        check("vegetation_height_per_roughness_m", finite(self.vegetation_height_per_roughness_m)
              and self.vegetation_height_per_roughness_m >= 0, self.vegetation_height_per_roughness_m, ">= 0 m")
        check("vegetation_cost", integer(self.vegetation_cost) and 0 <= self.vegetation_cost <= 99,
              self.vegetation_cost, "an integer in [0, 99]")

    def kernel_cells(self, resolution_m: float) -> int:
        """Side of the morphology kernel in cells, odd, >= 1."""
        cells = max(1, round(self.vehicle_size_m / resolution_m))
        return cells if cells % 2 == 1 else cells + 1


@dataclasses.dataclass(frozen=True)
class TraverseParams:
    """What a vehicle may do on a cell: the headings it may take, and how fast (extension).

    Heading bin k of N = ``heading_bins`` is psi_k = 2 pi k / N, in the map frame from +x
    counter-clockwise (the ``slope_dir`` convention). With g = (dh/dx, dh/dy) the fused ascent
    as a tan-slope vector and u_k = (cos psi_k, sin psi_k), a vehicle heading psi_k sees

        pitch tangent p_k = g . u_k                          (positive nose up),
        roll tangent  r_k = g_y cos psi_k - g_x sin psi_k,

    i.e. pitch = atan(tan(slope) cos(psi_k - slope_dir)), roll = atan(tan(slope) sin(psi_k - slope_dir)).
    A heading exceeds the limits when p_k > tan(max_pitch_up_deg), -p_k > tan(max_pitch_down_deg)
    or |r_k| > tan(max_roll_deg). The speed limit is the ``speed_table`` interpolated linearly at
    the cell's slope (held at the first and last points), capped at :meth:`max_speed`, and times
    max(0, 1 - roughness_speed_gain * roughness) where the roughness is known.
    """

    __pydantic_config__ = _FORBID

    enabled: bool = param(True, "make the headings_blocked and speed_limit layers.")
    max_pitch_up_deg: float = param(25.0, "steepest climb, deg, in (0, 90).")
    max_pitch_down_deg: float = param(25.0, "steepest descent, deg, in (0, 90).")
    max_roll_deg: float = param(15.0, "largest side tilt, deg, in (0, 90).")
    heading_bins: int = param(16, "N, headings per cell, 1..16 (one bit each of a uint16).")
    speed_table: tuple[tuple[float, float], ...] = param(
        ((0.0, 5.0), (10.0, 2.5), (16.7, 1.0)), "points (slope_deg, speed_mps), slopes strictly increasing in "
        "[0, 90), speeds >= 0. The default slows to 1 m/s at the paper's lethal slope, 16.7 deg.")
    max_speed_mps: float | None = param(None, "upper bound on the speed limit, m/s", unset="the table's first speed")
    roughness_speed_gain: float = param(0.0, "how much roughness (in [0, 1]) slows the vehicle; 0: not at all.")

    def __post_init__(self) -> None:
        for name in ("max_pitch_up_deg", "max_pitch_down_deg", "max_roll_deg"):
            value = getattr(self, name)
            check(name, finite(value) and 0 < value < 90, value, "in (0, 90) deg")
        check("heading_bins", integer(self.heading_bins) and 1 <= self.heading_bins <= 16, self.heading_bins,
              "an integer in [1, 16]")
        # The dataclass is frozen; a list of lists (Python callers) becomes the tuple of float pairs
        # the field declares, so the params stay hashable and compare equal to the default.
        object.__setattr__(self, "speed_table", _speed_table(self.speed_table))
        check("max_speed_mps", self.max_speed_mps is None or (finite(self.max_speed_mps) and self.max_speed_mps > 0),
              self.max_speed_mps, "None or > 0 m/s")
        check("roughness_speed_gain", finite(self.roughness_speed_gain) and self.roughness_speed_gain >= 0,
              self.roughness_speed_gain, ">= 0")

    def max_speed(self) -> float:
        """The effective upper bound on the speed limit, m/s: ``max_speed_mps`` or the table's first speed."""
        return self.speed_table[0][1] if self.max_speed_mps is None else float(self.max_speed_mps)


def _speed_table(given: object) -> tuple[tuple[float, float], ...]:
    """``given`` as a tuple of ``(slope_deg, speed_mps)`` float pairs, or ParamError naming ``speed_table``."""
    requirement = "at least one (slope_deg, speed_mps) pair"
    try:
        points = [tuple(point) for point in given]  # type: ignore[union-attr]
    except TypeError:
        check("speed_table", False, given, requirement)
    check("speed_table", len(points) >= 1 and all(len(point) == 2 for point in points), given, requirement)
    check("speed_table", all(finite(v) for point in points for v in point), given, "pairs of finite numbers")
    slopes = [float(slope) for slope, _ in points]
    speeds = [float(speed) for _, speed in points]
    check("speed_table", all(0 <= s < 90 for s in slopes), given, "points with slopes in [0, 90) deg")
    check("speed_table", all(a < b for a, b in zip(slopes, slopes[1:])), given,
          "points with strictly increasing slopes")
    check("speed_table", all(v >= 0 for v in speeds), given, "points with speeds >= 0 m/s")
    return tuple(zip(slopes, speeds))


@dataclasses.dataclass(frozen=True)
class ObstacleParams:
    """Things standing on the ground (extension): the ``obstacle`` layer, from the non-ground
    points a segmenter hands over with the ground cloud (raw clouds).

    A cell becomes an obstacle when an obstacle point falls in it, and stays one until a scan sees
    ground points in it and no obstacle point in it or next to it: a parked car does not vanish
    when the sensor looks away, and one that drives off is cleared by the ground seen where it
    stood.
    """

    __pydantic_config__ = _FORBID

    enabled: bool = param(False, "make the obstacle layer.")
    in_cost: bool = param(False, "fold it into the cost and lethal layers as lethal.")
    close_gaps_m: float = param(0.9, "gaps in the obstacle cells up to this wide, m, that no scan has seen "
                                "anything in (the unseen middle of a roof hit by a few rings), are obstacles too; "
                                "0: off.")
    ground_beneath_unknown: bool = param(True, "the ground under an obstacle is unknown: the hole fill neither "
                                         "fills from an obstacle cell nor across one (the unseen body and shadow "
                                         "of an object stay unknown instead of reading as ground), and what was "
                                         "fused in an obstacle cell before the obstacle was seen is forgotten "
                                         "while no scan sees ground in it.")

    def __post_init__(self) -> None:
        check("close_gaps_m", finite(self.close_gaps_m) and 0 <= self.close_gaps_m <= 10,
              self.close_gaps_m, "in [0, 10] m")
        check("ground_beneath_unknown", isinstance(self.ground_beneath_unknown, bool),
              self.ground_beneath_unknown, "true or false")

    def gap_kernel_cells(self, resolution_m: float) -> int:
        """Side of the closing kernel in cells, odd; 1 (no closing) when ``close_gaps_m`` is 0."""
        if self.close_gaps_m <= 0:
            return 1
        cells = round(self.close_gaps_m / resolution_m) + 1
        return cells if cells % 2 == 1 else cells + 1


@dataclasses.dataclass(frozen=True)
class CoreParams:
    """Everything the method needs; the ``core`` section of the service's config."""

    __pydantic_config__ = _FORBID

    grid: GridParams = table(GridParams, "The rolling window.")
    instant: InstantParams = table(InstantParams, "Per-cloud processing: binning, hole filling, smoothing.")
    fusion: FusionParams = table(FusionParams, "The distance-weighted 1-D Kalman update (eqs. 4-10).")
    lethal: LethalParams = table(LethalParams, "Lethal-slope cost map and vegetation filter.")
    traverse: TraverseParams = table(TraverseParams, "What a vehicle may do on a cell: the headings it may take, "
                                     "and how fast (extension).")
    obstacles: ObstacleParams = table(ObstacleParams, "Things standing on the ground (extension): the obstacle "
                                      "layer, from the non-ground points a segmenter hands over with the ground "
                                      "cloud (raw clouds).")
