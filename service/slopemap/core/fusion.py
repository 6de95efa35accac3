"""The distance-weighted 1-D Kalman update of the paper (eqs. 4-10), vectorised.

State per layer: value ``(H, W)`` float32, variance ``(H, W)`` float32 and known ``(H, W)`` bool.
Functions return new arrays and never write into their inputs, so snapshots can share them.
"""

from __future__ import annotations

import math

import numpy as np

from slopemap.core.params import FusionParams

TWO_PI = 2.0 * math.pi


def measurement_variance(distance_m: np.ndarray, params: FusionParams) -> np.ndarray:
    """v_new(d) = base + per_m d + far_gain max(0, d - far_start) (eq. 4); float32 like ``distance_m``."""
    d = distance_m
    return (params.variance_base + params.variance_per_m * d
            + params.variance_far_gain * np.maximum(d - params.variance_far_start_m, 0.0)).astype(np.float32, copy=False)


def wrap_angle(angle_rad: np.ndarray) -> np.ndarray:
    """Angles wrapped to (-pi, pi]."""
    a = np.asarray(angle_rad)
    kind = a.dtype.type if a.dtype.kind == "f" else np.float64
    two_pi, pi = kind(TWO_PI), kind(math.pi)
    # rint is much cheaper than remainder; exact for |angle| up to a few turns.
    wrapped = a - two_pi * np.rint(a * kind(1.0 / TWO_PI))
    wrapped = np.where(wrapped <= -pi, wrapped + two_pi, wrapped)
    return np.minimum(wrapped, pi).astype(kind, copy=False)


def predict(variance: np.ndarray, known: np.ndarray, params: FusionParams) -> np.ndarray:
    """Variance before the update: process noise added to known cells (extension; 0 in the paper)."""
    if params.process_noise == 0.0:
        return variance
    return np.where(known, variance + np.float32(params.process_noise), variance)


def _gain_and_variance(variance, known, v_new, observed, params: FusionParams):
    """Gain (eqs. 5-6) and the variance after the step (eqs. 9-10); first observations take v_new."""
    gain = variance / (variance + v_new)  # NaN where unknown: never used there
    new_var = np.where(observed, np.where(known, (1.0 - gain) * variance, v_new), variance)
    if params.variance_floor > 0.0:
        new_var = np.where(observed, np.maximum(new_var, np.float32(params.variance_floor)), new_var)
    return gain, new_var.astype(np.float32, copy=False)


def update_scalar(value: np.ndarray, variance: np.ndarray, known: np.ndarray, measured: np.ndarray,
                  v_new: np.ndarray, observed: np.ndarray, params: FusionParams):
    """One Kalman step for a scalar layer (eqs. 5, 7, 9).

    Cells not ``observed`` keep their state; a cell's first observation takes ``measured`` and
    ``v_new``. Returns ``(value, variance, known)``, new float32 / bool arrays.
    """
    gain, new_var = _gain_and_variance(variance, known, v_new, observed, params)
    stepped = np.where(known, value + gain * (measured - value), measured)
    new_value = np.where(observed, stepped, value).astype(np.float32, copy=False)
    return new_value, new_var, known | observed


def update_angle(angle: np.ndarray, variance: np.ndarray, known: np.ndarray, measured: np.ndarray,
                 v_new: np.ndarray, observed: np.ndarray, params: FusionParams):
    """Kalman step for an angle (eqs. 6, 8, 10) on the wrapped innovation.

    ``a <- wrap(a + k wrap(a_new - a))``, so averaging -179 and 179 deg gives 180 deg.
    """
    gain, new_var = _gain_and_variance(variance, known, v_new, observed, params)
    stepped = np.where(known, wrap_angle(angle + gain * wrap_angle(measured - angle)), measured)
    new_angle = np.where(observed, stepped, angle).astype(np.float32, copy=False)
    return new_angle, new_var, known | observed


def update_vector(vx: np.ndarray, vy: np.ndarray, variance: np.ndarray, known: np.ndarray,
                  mx: np.ndarray, my: np.ndarray, v_new: np.ndarray, observed: np.ndarray,
                  params: FusionParams):
    """Kalman step for a 2-D vector whose components share one variance (eqs. 5, 7, 9 per component).

    Returns ``(vx, vy, variance, known)``, new float32 / bool arrays.
    """
    gain, new_var = _gain_and_variance(variance, known, v_new, observed, params)
    out = []
    for value, measured in ((vx, mx), (vy, my)):
        stepped = np.where(known, value + gain * (measured - value), measured)
        out.append(np.where(observed, stepped, value).astype(np.float32, copy=False))
    return out[0], out[1], new_var, known | observed
