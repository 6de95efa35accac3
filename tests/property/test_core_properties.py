"""Property tests of the mapper: translation, rotation, and known cells never NaN."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from slopemap.core.layers import COST, COST_FREE, COST_LETHAL, DTYPE, HEIGHT, LETHAL, ROUGHNESS, ROUGHNESS_VAR, SLOPE, SLOPE_DIR, SLOPE_VAR, UNKNOWN_COST, VEGETATION
from slopemap.core.mapper import SlopeMapper
from slopemap.core.params import CoreParams, GridParams, InstantParams
from slopemap.core.pose import Pose

R = 0.5  # a binary fraction: cell centres and whole-cell shifts are exact in float
SMALL = CoreParams(grid=GridParams(resolution_m=R, size_m=12.5), instant=InstantParams(hole_fill_max_m=1.5))


def _terrain_cloud(seed: int, cx: float, cy: float, density: float) -> tuple[np.ndarray, np.ndarray]:
    """Random heights at cell centres around (cx, cy), a fraction ``density`` of them present."""
    rng = np.random.default_rng(seed)
    i, j = np.meshgrid(np.arange(-12, 13), np.arange(-12, 13))
    keep = rng.random(i.shape) < density
    x = (i[keep] + 0.5) * R + cx
    y = (j[keep] + 0.5) * R + cy
    z = rng.normal(0.0, 0.3, x.size) + 0.2 * x
    rough = rng.random(x.size)
    return np.column_stack([x, y, z]), rough


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), kx=st.integers(-40, 40), ky=st.integers(-40, 40),
       density=st.floats(0.3, 1.0))
def test_whole_cell_translation_of_terrain_and_vehicle_translates_the_map(seed, kx, ky, density):
    xyz, rough = _terrain_cloud(seed, 0.0, 0.0, density)
    a = SlopeMapper(SMALL).update(xyz, rough, Pose(0, (0.1, 0.2, 0.0)))
    moved = xyz + np.array([kx * R, ky * R, 0.0])
    b = SlopeMapper(SMALL).update(moved, rough, Pose(0, (0.1 + kx * R, 0.2 + ky * R, 0.0)))
    assert (b.origin_ix - a.origin_ix, b.origin_iy - a.origin_iy) == (kx, ky)
    for name in a.layers:
        if name == HEIGHT:
            np.testing.assert_array_equal(b.layers[name], a.layers[name])
        else:
            np.testing.assert_allclose(b.layers[name], a.layers[name], rtol=1e-5, atol=1e-6, err_msg=name)


@settings(max_examples=20, deadline=None)
@given(azimuth_deg=st.floats(-180, 180), turn_deg=st.floats(-180, 180), slope_deg=st.floats(3.0, 35.0))
def test_rotating_a_plane_rotates_the_ascent_direction(azimuth_deg, turn_deg, slope_deg):
    g = np.arange(-6.0, 6.0, 0.1)
    x, y = (a.ravel() for a in np.meshgrid(g, g))

    def mapped_direction(az_deg):
        az = math.radians(az_deg)
        z = math.tan(math.radians(slope_deg)) * (math.cos(az) * x + math.sin(az) * y)
        snap = SlopeMapper(SMALL).update(np.column_stack([x, y, z]), None, Pose(0, (0.0, 0.0, 0.0)))
        d = snap.layers[SLOPE_DIR]
        return np.angle(np.mean(np.exp(1j * d[np.isfinite(d)])))

    turned = mapped_direction(azimuth_deg + turn_deg)
    base = mapped_direction(azimuth_deg)
    diff = math.degrees(np.angle(np.exp(1j * (turned - base - math.radians(turn_deg)))))
    assert abs(diff) < 0.1


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(0, 400), nan_fraction=st.floats(0.0, 0.3),
       with_roughness=st.booleans(), paper=st.booleans())
def test_no_nan_in_a_cell_marked_known(seed, n, nan_fraction, with_roughness, paper):
    rng = np.random.default_rng(seed)
    xyz = rng.uniform(-8, 8, (n, 3))
    xyz[rng.random((n, 3)) < nan_fraction / 3] = np.nan
    xyz[rng.random(n) < 0.05, 2] = np.inf
    rough = rng.random(n) if with_roughness else None
    params = CoreParams(grid=SMALL.grid, instant=SMALL.instant)
    if paper:
        import dataclasses
        params = dataclasses.replace(params, fusion=dataclasses.replace(params.fusion, slope_fusion="paper"))
    mapper = SlopeMapper(params)
    for step in range(3):
        snap = mapper.update(xyz + step * 0.7, rough, Pose(step, (step * 0.7, 0.0, 0.0)))
    layers = snap.layers
    known = layers[COST] != UNKNOWN_COST
    np.testing.assert_array_equal(known, np.isfinite(layers[SLOPE]))
    assert np.isfinite(layers[SLOPE_VAR][known]).all()
    assert np.isin(layers[LETHAL], [0, 1, 255]).all()
    assert ((layers[LETHAL] == 255) == ~known).all()
    assert ((layers[VEGETATION] == 255) == ~known).all()
    # A candidate removed as vegetation costs core.lethal.vegetation_cost, never free (lethal when
    # the closing takes it back).
    vegetation = layers[VEGETATION] == 1
    assert np.isin(layers[COST][vegetation], [params.lethal.vegetation_cost, COST_LETHAL]).all()
    assert np.isin(layers[COST][~vegetation], [UNKNOWN_COST, COST_FREE, COST_LETHAL]).all()
    rk = np.isfinite(layers[ROUGHNESS])
    assert np.isfinite(layers[ROUGHNESS_VAR][rk]).all()
    assert ((layers[ROUGHNESS] >= 0) & (layers[ROUGHNESS] <= 1))[rk].all()
    for name, arr in layers.items():
        assert arr.dtype == DTYPE[name] and arr.shape == snap.shape and not arr.flags.writeable
    total = snap.stats
    assert total.points_in == n
    assert total.points_nonfinite + total.points_outside <= n
