"""Steps 2 and 3: one cloud's instantaneous map folded into the fused state, the slope (as a
gradient vector, or the paper's slope and direction) and the roughness.

The Kalman updates themselves are :mod:`slopemap.core.fusion`'s (through the :class:`Kernels`
set); this module says which arrays of the :class:`FusedState` each one reads and replaces, and
derives from the fused arrays what the later steps read (:class:`Slope`, :class:`Roughness`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from slopemap.core import fusion, stages
from slopemap.core.instant import Instant
from slopemap.core.kernels import Kernels
from slopemap.core.params import FusionParams
from slopemap.core.state import FusedState


@dataclasses.dataclass(frozen=True)
class Slope:
    """Step 2, the fused slope; float32 ``(H, W)``, NaN where unknown, unless stated.

    Attributes:
        slope_rad: magnitude atan(|grad h|).
        dir_rad: azimuth of steepest ascent, (-pi, pi].
        slope_var: variance of the fused slope (v_m).
        dir_var: variance of the fused direction (v_a), rad^2.
        known: bool, cells with a fused slope.
        grad_x, grad_y: the fused ascent as a gradient, m/m; 0 in paper fusion where the
            direction is unknown.
        dir_known: bool, cells whose ascent direction is known.
    """

    slope_rad: np.ndarray
    dir_rad: np.ndarray
    slope_var: np.ndarray
    dir_var: np.ndarray
    known: np.ndarray
    grad_x: np.ndarray
    grad_y: np.ndarray
    dir_known: np.ndarray


@dataclasses.dataclass(frozen=True)
class Roughness:
    """Step 3, the fused roughness and its gradient; float32 ``(H, W)`` unless stated.

    Attributes:
        value, var: fused roughness in [0, 1] and its variance; NaN where unknown.
        known: bool, cells with a fused roughness.
        grad_x, grad_y: d roughness / dx, dy, 1/m, read only where ``grad_ok``.
        grad_ok: bool, cells whose gradient is valid.
        grad_norm_per_m: |grad roughness|, 1/m; NaN where not ``grad_ok``.
    """

    value: np.ndarray
    var: np.ndarray
    known: np.ndarray
    grad_x: np.ndarray
    grad_y: np.ndarray
    grad_ok: np.ndarray
    grad_norm_per_m: np.ndarray


def within_range(mask: np.ndarray, distance_m: np.ndarray, max_range_m: float) -> np.ndarray:
    """``mask`` limited to cells no farther than ``max_range_m``; bool ``(H, W)``."""
    return mask if math.isinf(max_range_m) else mask & (distance_m <= max_range_m)


def _fuse_gradient_vector(state: FusedState, instant: Instant, v_new: np.ndarray, observed: np.ndarray,
                          fp: FusionParams, kernels: Kernels) -> tuple[FusedState, Slope]:
    """Step 2, ``slope_fusion = "vector"``: fuse (dh/dx, dh/dy), then take slope and azimuth."""
    # With the slope of the fused gradient; the direction's variance by the delta method, rad^2,
    # inf where the fused gradient is exactly zero.
    fx, fy, g_var, g_known, slope_rad, dir_rad, dir_var = kernels.update_vector_and_slope(
        (state["grad_x"], state["grad_y"]), fusion.predict(state["grad_var"], state["grad_known"], fp),
        state["grad_known"], (instant.grad_x, instant.grad_y), v_new, observed, fp)
    state = state.replaced(grad_x=fx, grad_y=fy, grad_var=g_var, grad_known=g_known)
    # The direction is known wherever the gradient is, but for an exactly zero gradient; such a cell
    # is flat, and flat cells are never steep enough for a direction to matter, so ``g_known`` is
    # kept as the direction's mask rather than paying a full-grid test for zeros.
    return state, Slope(slope_rad, dir_rad, g_var, dir_var, g_known, fx, fy, g_known)


def _fuse_slope_and_direction(state: FusedState, instant: Instant, v_new: np.ndarray, observed: np.ndarray,
                              fp: FusionParams, kernels: Kernels) -> tuple[FusedState, Slope]:
    """Step 2, ``slope_fusion = "paper"``: fuse slope as a scalar and direction as an angle (eqs. 7-8)."""
    slope_new, dir_new = stages.slope_and_direction(instant.grad_x, instant.grad_y)
    slope_rad, slope_var, slope_known = kernels.update_scalar(
        state["slope"], fusion.predict(state["slope_var"], state["slope_known"], fp),
        state["slope_known"], slope_new, v_new, observed, fp)
    dir_observed = observed
    if fp.direction_min_slope_deg > 0.0:
        dir_observed = observed & (slope_new >= math.radians(fp.direction_min_slope_deg))
    dir_rad, dir_var, dir_known = fusion.update_angle(
        state["slope_dir"], fusion.predict(state["slope_dir_var"], state["dir_known"], fp),
        state["dir_known"], dir_new, v_new, dir_observed, fp)
    state = state.replaced(slope=slope_rad, slope_var=slope_var, slope_known=slope_known,
                           slope_dir=dir_rad, slope_dir_var=dir_var, dir_known=dir_known)
    # The vegetation test needs the ascent as a vector; a cell without a direction has none.
    tan_slope = np.where(dir_known, np.tan(slope_rad), 0.0)
    fx, fy = tan_slope * np.cos(dir_rad), tan_slope * np.sin(dir_rad)
    return state, Slope(slope_rad, dir_rad, slope_var, dir_var, slope_known, fx, fy, dir_known)


def fuse_slope(state: FusedState, instant: Instant, v_new: np.ndarray, observed: np.ndarray,
               fp: FusionParams, kernels: Kernels) -> tuple[FusedState, Slope]:
    """Step 2: the distance-weighted Kalman update of slope and direction (eqs. 4-10)."""
    fuse = _fuse_gradient_vector if fp.slope_fusion == "vector" else _fuse_slope_and_direction
    return fuse(state, instant, v_new, observed, fp, kernels)


def fuse_roughness(state: FusedState, instant: Instant, distance_m: np.ndarray, v_new: np.ndarray,
                   fp: FusionParams, resolution_m: float, kernels: Kernels) -> tuple[FusedState, Roughness]:
    """Step 3: fuse roughness directly (when the cloud has it), then take its gradient."""
    rough, rough_var, rough_known = state["roughness"], state["roughness_var"], state["roughness_known"]
    if instant.roughness is not None:
        rough, rough_var, rough_known = kernels.update_scalar(
            rough, fusion.predict(rough_var, rough_known, fp), rough_known, instant.roughness, v_new,
            within_range(instant.valid, distance_m, fp.max_range_m), fp)
        state = state.replaced(roughness=rough, roughness_var=rough_var, roughness_known=rough_known)
    if rough_known.any():
        rgx, rgy, rgrad_ok = stages.gradient(rough, rough_known, resolution_m)
        rgrad = kernels.gradient_norm(rgx, rgy, rgrad_ok)
    else:  # no cell has a roughness yet: the layer stays unknown and the filter idle
        rgx = rgy = rgrad = rough
        rgrad_ok = rough_known
    return state, Roughness(rough, rough_var, rough_known, rgx, rgy, rgrad_ok, rgrad)
