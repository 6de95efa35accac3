"""Elementwise kernels over whole grids, on OpenCV.

OpenCV's arithmetic does the same IEEE float32 operations as numpy's, but vectorised across its
thread pool (``cv2.setNumThreads``), and its masked copy does not branch per cell, which numpy's
``where`` does on the ring-shaped masks of a LiDAR map. On a 1000 x 1000 grid each call here is
two to four times cheaper than its numpy form.

Arrays are contiguous float32 (values) or bool (masks) of any shape up to 2-D; results are new
arrays of that shape. OpenCV sees a 1-D array as a column, so shapes are restored on the way out.
"""

from __future__ import annotations

import cv2
import numpy as np


def mat(array: np.ndarray) -> np.ndarray:
    """A 2-D view of a contiguous 0-, 1- or 2-D array, as OpenCV needs it (no copy)."""
    a = np.ascontiguousarray(array)
    return a if a.ndim == 2 else a.reshape(1, -1)


def mask8(mask: np.ndarray) -> np.ndarray:
    """A bool (or uint8 0/1) mask as the 2-D uint8 view OpenCV takes as a mask (no copy when contiguous)."""
    m = mat(mask)
    return m if m.dtype == np.uint8 else m.astype(bool, copy=False).view(np.uint8)


def select(mask: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.where(mask, a, b)`` for float32 ``a`` and ``b`` of one shape: a new array."""
    out = mat(b).copy()
    cv2.copyTo(mat(a), mask8(mask), out)
    return out.reshape(np.shape(b))


def put(mask: np.ndarray, a: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``out[mask] = a[mask]`` in place, for a contiguous float32 ``out``; returns ``out``."""
    cv2.copyTo(mat(a), mask8(mask), mat(out))
    return out


def lerp(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``a + t * (b - a)``, float32, evaluated in that order (a new array of ``a``'s shape)."""
    a2 = mat(a)
    out = cv2.subtract(mat(b), a2)
    cv2.multiply(out, mat(t), dst=out)
    cv2.add(out, a2, dst=out)
    return out.reshape(np.shape(a))


def norm2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a * a + b * b``, float32, rounded as numpy rounds it."""
    a2, b2 = mat(a), mat(b)
    out = cv2.multiply(a2, a2)
    cv2.add(out, cv2.multiply(b2, b2), dst=out)
    return out.reshape(np.shape(a))


def hypot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``sqrt(a * a + b * b)``, float32, rounded as numpy rounds it.

    Not ``cv2.magnitude``: its vector body fuses the multiply-add and its scalar head does not,
    so its last bit depends on where the array happens to sit in memory.
    """
    out = norm2(a, b)
    cv2.sqrt(out, dst=out)
    return out
