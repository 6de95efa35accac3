"""The distance-weighted 1-D Kalman update of the paper (eqs. 4-10), vectorised.

State per layer: value ``(H, W)`` float32, variance ``(H, W)`` float32 and known ``(H, W)`` bool.
Functions return new arrays and never write into their inputs, so snapshots can share them.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from slopemap.core import ops, stages
from slopemap.core.params import FusionParams

TWO_PI = 2.0 * math.pi


def measurement_variance(distance_m: np.ndarray, params: FusionParams) -> np.ndarray:
    """v_new(d) = base + per_m d + far_gain max(0, d - far_start) (eq. 4); float32 of ``distance_m``'s shape."""
    d = ops.mat(np.asarray(distance_m, np.float32))
    # addWeighted and threshold take plain doubles; OpenCV's scalar arguments would turn a
    # 1 x 1 array into a 4 x 1 one.
    out = cv2.addWeighted(d, params.variance_per_m, d, 0.0, params.variance_base)
    far = cv2.addWeighted(d, params.variance_far_gain, d, 0.0,
                          -params.variance_far_gain * params.variance_far_start_m)
    cv2.threshold(far, 0.0, 0.0, cv2.THRESH_TOZERO, dst=far)
    cv2.add(out, far, dst=out)
    return out.reshape(np.shape(distance_m))


def wrap_angle(angle_rad: np.ndarray) -> np.ndarray:
    """Angles wrapped to (-pi, pi]: a new array of the input's shape (float32 stays float32)."""
    a = np.asarray(angle_rad)
    kind = a.dtype.type if a.dtype.kind == "f" else np.float64
    two_pi, pi = kind(TWO_PI), kind(math.pi)
    # rint is much cheaper than remainder; exact for |angle| up to a few turns.
    turns = np.atleast_1d(a * kind(1.0 / TWO_PI))
    np.rint(turns, out=turns)
    turns *= two_pi
    wrapped = np.subtract(a, turns, dtype=kind)
    # -pi belongs to +pi; arithmetic on the mask, since np.where branches per cell.
    wrapped += (wrapped <= -pi) * two_pi
    np.minimum(wrapped, pi, out=wrapped)
    return wrapped.reshape(a.shape)


def predict(variance: np.ndarray, known: np.ndarray, params: FusionParams) -> np.ndarray:
    """Variance before the update: process noise added to known cells (extension; 0 in the paper)."""
    if params.process_noise == 0.0:
        return variance
    var = ops.mat(variance)
    return ops.put(known, cv2.addWeighted(var, 1.0, var, 0.0, params.process_noise), var.copy()).reshape(
        np.shape(variance))


def _step(variance, known, v_new, observed, params: FusionParams):
    """Gain (eqs. 5-6), the variance after the step (eqs. 9-10), and where each case applies.

    Returns ``(gain, new variance, update, first)``: ``update`` marks known cells that are
    observed (the Kalman step), ``first`` unknown cells that are (they take the measurement).
    """
    var = ops.mat(variance)
    gain = cv2.divide(var, cv2.add(var, ops.mat(v_new)))  # NaN where unknown: never read there
    observed8 = ops.mask8(observed)
    update = cv2.bitwise_and(observed8, ops.mask8(known))
    first = cv2.subtract(observed8, update)
    new_var = var.copy()
    ops.put(update, cv2.multiply(gain, ops.mat(v_new)), new_var)  # (1 - k) v = k v_new, one pass fewer
    ops.put(first, v_new, new_var)
    if params.variance_floor > 0.0:
        ops.put(observed8, np.maximum(new_var, np.float32(params.variance_floor)), new_var)
    return gain, new_var.reshape(np.shape(variance)), update, first


def _fused(value, stepped, measured, update, first):
    """The value after the step: ``stepped`` where ``update``, ``measured`` where ``first``, else ``value``."""
    out = ops.mat(value).copy()
    ops.put(update, stepped, out)
    ops.put(first, measured, out)
    return out.reshape(np.shape(value))


def update_scalar(value: np.ndarray, variance: np.ndarray, known: np.ndarray, measured: np.ndarray,
                  v_new: np.ndarray, observed: np.ndarray, params: FusionParams):
    """One Kalman step for a scalar layer (eqs. 5, 7, 9).

    Cells not ``observed`` keep their state; a cell's first observation takes ``measured`` and
    ``v_new``. All arrays share one shape; values and variances are contiguous float32. Returns
    ``(value, variance, known)``, new float32 / bool arrays.
    """
    gain, new_var, update, first = _step(variance, known, v_new, observed, params)
    stepped = ops.lerp(value, measured, gain)
    return _fused(value, stepped, measured, update, first), new_var, known | observed


def update_angle(angle: np.ndarray, variance: np.ndarray, known: np.ndarray, measured: np.ndarray,
                 v_new: np.ndarray, observed: np.ndarray, params: FusionParams):
    """Kalman step for an angle (eqs. 6, 8, 10) on the wrapped innovation.

    ``a <- wrap(a + k wrap(a_new - a))``, so averaging -179 and 179 deg gives 180 deg.
    """
    gain, new_var, update, first = _step(variance, known, v_new, observed, params)
    with np.errstate(invalid="ignore"):  # NaN angles of unknown cells are never kept
        stepped = wrap_angle(angle + gain.reshape(np.shape(angle)) * wrap_angle(measured - angle))
    return _fused(angle, stepped, measured, update, first), new_var, known | observed


def update_vector(value: tuple[np.ndarray, np.ndarray], variance: np.ndarray, known: np.ndarray,
                  measured: tuple[np.ndarray, np.ndarray], v_new: np.ndarray, observed: np.ndarray,
                  params: FusionParams):
    """Kalman step for a 2-D vector whose components share one variance (eqs. 5, 7, 9 per component).

    :func:`update_scalar`'s arguments, with ``value`` and ``measured`` each an ``(x, y)`` pair of
    arrays. Returns ``(vx, vy, variance, known)``, new float32 / bool arrays.
    """
    (vx, vy), (mx, my) = value, measured
    gain, new_var, update, first = _step(variance, known, v_new, observed, params)
    return (_fused(vx, ops.lerp(vx, mx, gain), mx, update, first),
            _fused(vy, ops.lerp(vy, my, gain), my, update, first), new_var, known | observed)


def update_vector_and_slope(value: tuple[np.ndarray, np.ndarray], variance: np.ndarray, known: np.ndarray,
                            measured: tuple[np.ndarray, np.ndarray], v_new: np.ndarray, observed: np.ndarray,
                            params: FusionParams):
    """:func:`update_vector`, then the slope of the fused gradient
    (:func:`slopemap.core.stages.slope_of_gradient`).

    Returns ``(vx, vy, variance, known, slope_rad, dir_rad, dir_var)``: the fused gradient (float32,
    m/m), its variance and known mask, its slope and ascent azimuth (rad) and the azimuth's
    variance (rad^2), new arrays of the inputs' shape.
    """
    vx, vy, var, kn = update_vector(value, variance, known, measured, v_new, observed, params)
    return (vx, vy, var, kn, *stages.slope_of_gradient(vx, vy, var))
