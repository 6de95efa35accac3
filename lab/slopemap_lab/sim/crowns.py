"""Porous tree crowns: ellipsoids that overhang the ground, which a height field cannot hold.

A crown is an ellipsoid with a vertical axis: centre ``(x, y, z)`` (absolute, map frame), a
horizontal radius and a vertical radius, and a foliage density (an extinction coefficient, 1/m).
A ray crossing a crown is stopped inside it with probability ``1 - exp(-density * chord)``, at a
depth along the chord drawn from the same exponential law (Beer-Lambert: foliage stops light as a
uniform absorbing medium would), so a dense crown returns from its skin and a sparse one from
anywhere inside, and some rays pass through to the ground. A ray crossing several crowns is
stopped by the first stop along it: each crown's stop is drawn independently and the nearest kept,
which is exact for independent media.

Rows of crowns are float64 ``(K, 6)``: x, y, z_centre (m), radius_h, radius_v (m), density (1/m).
"""

from __future__ import annotations

import math

import numpy as np

#: Columns of a crowns array.
CROWN_COLUMNS = 6
#: Column blocks over which the crowns a ray fan can meet are culled at once (rays of a block share
#: a few degrees of azimuth, so a crown outside their cone is skipped for the whole block).
CULL_RAYS = 4096


def crown(x: float, y: float, bottom_m: float, top_m: float, radius_m: float, density_per_m: float = 1.5,
          ground_m: float = 0.0) -> tuple[float, ...]:
    """A crown over ``(x, y)`` from ``bottom_m`` to ``top_m`` above ``ground_m`` (the ground's height
    there), ``radius_m`` across (a row of :attr:`~slopemap_lab.sim.objects.ObjectSet.crowns`)."""
    if not 0 <= bottom_m < top_m:
        raise ValueError(f"bottom_m must be >= 0 and below top_m, got {bottom_m!r}, {top_m!r}")
    return (x, y, ground_m + (bottom_m + top_m) / 2.0, radius_m, (top_m - bottom_m) / 2.0, density_per_m)


def check_crowns(crowns: np.ndarray) -> np.ndarray:
    """``crowns`` as float64 ``(K, 6)``, or ``ValueError`` naming what is wrong."""
    a = np.asarray(crowns, dtype=np.float64)
    if a.size == 0:
        return np.zeros((0, CROWN_COLUMNS))
    if a.ndim != 2 or a.shape[1] != CROWN_COLUMNS:
        raise ValueError(f"crowns must be an array of shape (n, {CROWN_COLUMNS}), got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"crowns must be finite, got {a!r}")
    if (a[:, 3:5] <= 0).any():
        raise ValueError(f"every radius of crowns must be > 0 m, got {a[:, 3:5]!r}")
    if (a[:, 5] < 0).any():
        raise ValueError(f"every density of crowns must be >= 0 per m, got {a[:, 5]!r}")
    return a


def chords(origins: np.ndarray, dirs: np.ndarray, crowns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where rays cross crowns: ``(enter_m, length_m)``, float64 ``(R, K)``; ``length_m`` is 0 for
    a ray that misses a crown (or meets it only behind the origin).

    Args:
        origins: float64 ``(R, 3)`` ray origins, map frame, m.
        dirs: float64 ``(R, 3)`` unit directions.
        crowns: float64 ``(K, 6)``.
    """
    c = crowns[None, :, 0:3]
    scale = np.concatenate([crowns[:, 3:4], crowns[:, 3:4], crowns[:, 4:5]], axis=1)[None]
    # In the crown's scaled frame the ellipsoid is the unit sphere: |o' + t d'|^2 = 1.
    o = (origins[:, None, :] - c) / scale
    d = dirs[:, None, :] / scale
    a = np.einsum("rkj,rkj->rk", d, d)
    b = np.einsum("rkj,rkj->rk", o, d)
    cc = np.einsum("rkj,rkj->rk", o, o) - 1.0
    disc = b * b - a * cc
    root = np.sqrt(np.maximum(disc, 0.0))
    t0 = (-b - root) / a
    t1 = (-b + root) / a
    enter = np.maximum(t0, 0.0)  # an origin inside a crown starts its chord at the origin
    length = np.where((disc > 0) & (t1 > 0), t1 - enter, 0.0)
    return enter, length


def first_stop(origins: np.ndarray, dirs: np.ndarray, max_range_m: np.ndarray, crowns: np.ndarray,
               rng: np.random.Generator) -> np.ndarray:
    """Range at which each ray is stopped by foliage, m, float64 ``(R,)``; ``inf`` where it passes
    through every crown it meets before ``max_range_m`` (float ``(R,)``, e.g. its ground hit).

    Rays are culled per block of :data:`CULL_RAYS` against each crown's bounding sphere (the cone
    of the block's directions, widened by its origins' spread), so a crown costs only the rays
    that can reach it. Draws from ``rng`` only for crossings, in a fixed order: reproducible.
    """
    n = len(dirs)
    out = np.full(n, np.inf)
    if n == 0 or len(crowns) == 0:
        return out
    centres = crowns[:, 0:3]
    bound = np.max(crowns[:, 3:5], axis=1)
    for r0 in range(0, n, CULL_RAYS):
        sl = slice(r0, min(n, r0 + CULL_RAYS))
        o, d, reach = origins[sl], dirs[sl], max_range_m[sl]
        hit = _cull(o, d, float(np.max(reach)), centres, bound)
        if not hit.any():
            continue
        k = crowns[hit]
        enter, length = chords(o, d, k)
        length = np.minimum(length, np.maximum(reach[:, None] - enter, 0.0))  # nothing past the ground
        crossing = length > 0
        if not crossing.any():
            continue
        dens = np.broadcast_to(k[None, :, 5], length.shape)[crossing]
        chord = length[crossing]
        p_stop = -np.expm1(-dens * chord)
        u = rng.random((2, len(chord)))
        stopped = u[0] < p_stop
        # Depth of the stop, exponential truncated to the chord (inverse CDF).
        with np.errstate(divide="ignore", invalid="ignore"):
            depth = np.where(dens > 0, -np.log1p(-u[1] * p_stop) / np.where(dens > 0, dens, 1.0), 0.0)
        stop = np.full(length.shape, np.inf)
        stop[crossing] = np.where(stopped, enter[crossing] + np.minimum(depth, chord), np.inf)
        out[sl] = stop.min(axis=1)
    return out


def _cull(origins: np.ndarray, dirs: np.ndarray, reach_m: float, centres: np.ndarray,
          bound_m: np.ndarray) -> np.ndarray:
    """bool ``(K,)``: crowns whose bounding sphere the block of rays can reach."""
    o_mid = origins.mean(axis=0)
    spread = float(np.max(np.linalg.norm(origins - o_mid, axis=1)))
    axis = dirs.mean(axis=0)
    norm = float(np.linalg.norm(axis))
    to_c = centres - o_mid
    dist = np.linalg.norm(to_c, axis=1)
    near = dist - bound_m - spread <= reach_m
    if norm < 1e-6:  # directions all round: only the range test
        return near
    axis = axis / norm
    half = float(np.max(np.arccos(np.clip(dirs @ axis, -1.0, 1.0))))
    if half >= math.pi / 2:
        return near
    with np.errstate(invalid="ignore", divide="ignore"):
        ang = np.arccos(np.clip(to_c @ axis / np.maximum(dist, 1e-12), -1.0, 1.0))
        widen = np.arcsin(np.clip((bound_m + spread) / np.maximum(dist, 1e-12), 0.0, 1.0))
    return near & ((ang <= half + widen) | (dist <= bound_m + spread))
