"""Property tests of the refinement of a segmentation's labels: it only ever takes ground away,
leaves smooth ground alone, and its heights are those of the labels it returns."""

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from slopemap.segment import SegmentationParams, height_above_ground
from slopemap.segment.refine import Refinement, refine_ground

P = SegmentationParams()
SPEC = Refinement.of(P)


def _cloud(seed: int, n: int, nonfinite: int) -> np.ndarray:
    """Points over a 20 m square at random heights up to 3 m, some of them not finite."""
    rng = np.random.default_rng(seed)
    xyz = np.column_stack([rng.uniform(-10, 10, n), rng.uniform(-10, 10, n), rng.uniform(-1, 2, n)])
    xyz[rng.choice(n, size=min(nonfinite, n), replace=False), rng.integers(0, 3)] = np.nan
    return xyz.astype(np.float32)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(0, 3000), nonfinite=st.integers(0, 50),
       share=st.floats(0.0, 1.0))
def test_refinement_only_takes_ground_away_and_its_heights_match_its_labels(seed, n, nonfinite, share):
    xyz = _cloud(seed, n, nonfinite)
    rng = np.random.default_rng(seed + 1)
    labels = (rng.random(n) < share) & np.isfinite(xyz).all(axis=1)
    ground, hag = refine_ground(xyz, labels, SPEC)
    assert ground.dtype == bool and ground.shape == (n,) and hag.dtype == np.float32 and hag.shape == (n,)
    assert not (ground & ~labels).any()
    assert (hag[ground] == 0).all()
    assert np.isnan(hag[~np.isfinite(xyz).all(axis=1)]).all()
    np.testing.assert_array_equal(hag, height_above_ground(xyz, ground, cell_m=P.height_cell_m,
                                                           fill_m=P.height_fill_m))


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), gx=st.floats(-0.6, 0.6), gy=st.floats(-0.6, 0.6),
       bump_m=st.floats(0.0, 2.0), spread_m=st.floats(1.5, 6.0))
def test_smooth_ground_all_labelled_ground_stays_ground(seed, gx, gy, bump_m, spread_m):
    # A plane with a smooth hill on it, no steeper than 45 deg anywhere, sampled every 10 cm with
    # 2 cm noise. (Steeper than about 50 deg, one 0.3 m cell spans more than a step, and the points
    # a step above its lowest go, as a roof's edge over the ground below it does.)
    rng = np.random.default_rng(seed)
    x, y = np.meshgrid(np.arange(-10.0, 10.0, 0.1), np.arange(-10.0, 10.0, 0.1))
    z = gx * x + gy * y + bump_m * np.exp(-(x * x + y * y) / (2 * spread_m * spread_m))
    dz_dy, dz_dx = np.gradient(z, 0.1)
    assume(np.hypot(dz_dx, dz_dy).max() <= 1.0)
    xyz = np.column_stack([x.ravel(), y.ravel(), z.ravel() + rng.normal(0, 0.02, x.size)]).astype(np.float32)
    ground, _ = refine_ground(xyz, np.ones(len(xyz), bool), SPEC)
    assert ground.all()
