"""Map quality against ground truth on the same lattice: pure functions on arrays.

Layer conventions as in :mod:`slopemap.core.layers` (slope NaN unknown; lethal and vegetation
uint8 with 255 unknown). Truth layers as :meth:`slopemap_lab.sim.scenes.Scene.truth` returns them
(``vegetation`` there means "canopy present").
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import numpy as np

from slopemap.core.lethal import open_close  # the method's own clean-up, for the filter-off baseline
from slopemap.core.params import LethalParams

_UNKNOWN_U8 = 255


def disc_mask(shape: tuple[int, int], resolution_m: float, origin_m: tuple[float, float],
              centre_xy: tuple[float, float], radius_m: float) -> np.ndarray:
    """Cells whose centre lies within ``radius_m`` of ``centre_xy`` (map frame, m)."""
    rows, cols = shape
    x = origin_m[0] + (np.arange(cols) + 0.5) * resolution_m
    y = origin_m[1] + (np.arange(rows) + 0.5) * resolution_m
    return (x[None, :] - centre_xy[0]) ** 2 + (y[:, None] - centre_xy[1]) ** 2 <= radius_m * radius_m


@dataclasses.dataclass(frozen=True)
class Disc:
    """The cells a map is scored on: those within ``radius_m`` of the vehicle, on the map's lattice.

    Attributes:
        resolution_m: the cell side, m.
        origin_m: the min corner of cell ``[0, 0]``, map frame, m.
        vehicle_xy: the disc's centre, map frame, m.
        radius_m: m.
    """

    resolution_m: float
    origin_m: tuple[float, float]
    vehicle_xy: tuple[float, float]
    radius_m: float = 20.0

    def mask(self, shape: tuple[int, int]) -> np.ndarray:
        """:func:`disc_mask` of the disc on an array of ``shape``."""
        return disc_mask(shape, self.resolution_m, self.origin_m, self.vehicle_xy, self.radius_m)


def wrap_rad(a: np.ndarray) -> np.ndarray:
    """Wrap angles to (-pi, pi]."""
    return np.pi - np.mod(np.pi - a, 2 * np.pi)


def slope_rmse_deg(slope: np.ndarray, true_slope: np.ndarray, mask: np.ndarray) -> float:
    """RMS of the slope error over ``mask`` cells with a known slope, deg (NaN if none)."""
    m = mask & np.isfinite(slope)
    if not m.any():
        return math.nan
    err = np.degrees(slope[m].astype(np.float64) - true_slope[m])
    return float(np.sqrt(np.mean(err * err)))


def direction_error_deg(slope_dir: np.ndarray, true_dir: np.ndarray, true_slope: np.ndarray,
                        mask: np.ndarray, *, min_true_slope_deg: float = 5.0) -> dict[str, float]:
    """Wrapped ascent-direction error where the true slope is at least ``min_true_slope_deg``.

    Returns ``mean``, ``median`` and ``p90`` of ``|wrap(dir - true_dir)|`` in deg, and ``cells``.
    """
    m = mask & np.isfinite(slope_dir) & (true_slope >= math.radians(min_true_slope_deg))
    if not m.any():
        return {"mean": math.nan, "median": math.nan, "p90": math.nan, "cells": 0}
    err = np.degrees(np.abs(wrap_rad(slope_dir[m].astype(np.float64) - true_dir[m])))
    return {"mean": float(err.mean()), "median": float(np.median(err)),
            "p90": float(np.percentile(err, 90)), "cells": int(m.sum())}


def lethal_scores(lethal: np.ndarray, true_lethal: np.ndarray, mask: np.ndarray) -> dict[str, float]:
    """Precision, recall and IoU of the map's lethal cells against the truth, over known ``mask``
    cells (lethal != 255). A score with an empty denominator is NaN."""
    known = mask & (lethal != _UNKNOWN_U8)
    pred = known & (lethal == 1)
    true = known & (true_lethal == 1)
    tp = int((pred & true).sum())
    fp = int((pred & ~true).sum())
    fn = int((~pred & true).sum())
    div = lambda a, b: a / b if b else math.nan  # noqa: E731
    return {"precision": div(tp, tp + fp), "recall": div(tp, tp + fn), "iou": div(tp, tp + fp + fn),
            "tp": tp, "fp": fp, "fn": fn}


def false_lethal_under_vegetation(layers: Mapping[str, np.ndarray], truth: Mapping[str, np.ndarray],
                                  mask: np.ndarray, resolution_m: float, *, lethal_slope_deg: float = LethalParams.lethal_slope_deg,
                                  kernel_cells: int | None = None) -> dict[str, float]:
    """Area (m^2) of lethal cells where the truth has canopy and no lethal slope.

    Returns:
        ``filtered_m2``: from the map's ``lethal`` layer (vegetation filter as configured);
        ``candidate_m2``: raw candidates ``slope > lethal_slope_deg`` (before filter and morphology);
        ``unfiltered_m2`` (with ``kernel_cells``): the candidates opened and closed with that
        kernel, i.e. the lethal layer the method would give with the filter off;
        ``removed_fraction``: ``1 - filtered / unfiltered`` (or ``/ candidate`` without a kernel).
    """
    cell = resolution_m * resolution_m
    slope = layers["slope"]
    known = np.isfinite(slope)
    false_zone = mask & (truth["vegetation"] == 1) & (truth["lethal"] == 0)
    lethal = layers["lethal"]
    filtered = float((false_zone & (lethal == 1)).sum()) * cell
    candidate_mask = known & (np.nan_to_num(slope, nan=0.0) > math.radians(lethal_slope_deg))
    out = {"filtered_m2": filtered, "candidate_m2": float((false_zone & candidate_mask).sum()) * cell}
    ref = out["candidate_m2"]
    if kernel_cells is not None:
        unfiltered = open_close(candidate_mask, kernel_cells) & known
        out["unfiltered_m2"] = ref = float((false_zone & unfiltered).sum()) * cell
    out["removed_fraction"] = 1.0 - filtered / ref if ref else math.nan
    return out


def coverage(slope: np.ndarray, mask: np.ndarray) -> float:
    """Fraction of ``mask`` cells with a known slope."""
    n = int(mask.sum())
    return float((mask & np.isfinite(slope)).sum()) / n if n else math.nan


def evaluate(layers: Mapping[str, np.ndarray], truth: Mapping[str, np.ndarray], disc: Disc, *,
             lethal_slope_deg: float = LethalParams.lethal_slope_deg, min_true_slope_deg: float = 5.0,
             kernel_cells: int | None = None) -> dict[str, float]:
    """Every metric over the cells of ``disc`` (within its radius of the vehicle), flat dict.

    Keys: ``slope_rmse_deg``, ``dir_err_mean_deg``, ``dir_err_median_deg``, ``dir_err_p90_deg``,
    ``lethal_precision``, ``lethal_recall``, ``lethal_iou``, ``false_lethal_veg_m2`` (filtered),
    ``false_candidate_veg_m2``, ``false_lethal_veg_unfiltered_m2`` (with ``kernel_cells``),
    ``veg_removed_fraction``, ``coverage``, ``true_lethal_m2`` (known cells).
    """
    slope = layers["slope"]
    resolution_m = disc.resolution_m
    mask = disc.mask(slope.shape)
    d = direction_error_deg(layers["slope_dir"], truth["slope_dir"], truth["slope"], mask,
                            min_true_slope_deg=min_true_slope_deg)
    ls = lethal_scores(layers["lethal"], truth["lethal"], mask)
    fv = false_lethal_under_vegetation(layers, truth, mask, resolution_m,
                                       lethal_slope_deg=lethal_slope_deg, kernel_cells=kernel_cells)
    known = mask & (layers["lethal"] != _UNKNOWN_U8)
    out = {
        "slope_rmse_deg": slope_rmse_deg(slope, truth["slope"], mask),
        "dir_err_mean_deg": d["mean"],
        "dir_err_median_deg": d["median"],
        "dir_err_p90_deg": d["p90"],
        "lethal_precision": ls["precision"],
        "lethal_recall": ls["recall"],
        "lethal_iou": ls["iou"],
        "false_lethal_veg_m2": fv["filtered_m2"],
        "false_candidate_veg_m2": fv["candidate_m2"],
        "veg_removed_fraction": fv["removed_fraction"],
        "coverage": coverage(slope, mask),
        "true_lethal_m2": float((known & (truth["lethal"] == 1)).sum()) * resolution_m ** 2,
    }
    if "unfiltered_m2" in fv:
        out["false_lethal_veg_unfiltered_m2"] = fv["unfiltered_m2"]
    return out
