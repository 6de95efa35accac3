"""Property tests of wild returns (multipath, rain, dust, retro-reflectors): a few absurd points in
some clouds move no cell's slope by more than a degree, and no layer disagrees with another about
a cell."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from slopemap.core import layers
from slopemap.core.mapper import SlopeMapper
from slopemap.core.params import CoreParams, GridParams
from slopemap.core.pose import Pose

PARAMS = CoreParams(grid=GridParams(resolution_m=0.5, size_m=20.0))
CLOUDS = 8
#: Height offsets of wild returns, m: a retro-reflector's far ghost, rain near the sensor, multipath
#: under the ground.
WILD_DZ = st.sampled_from([1e6, -1e6, 1e3, 40.0, 8.0, -5.0, -25.0])


def _plane(slope_deg: float, azimuth_deg: float, cx: float, seed: int) -> np.ndarray:
    """A plane's points every 0.15 m within 8 m of (cx, 0), 2 cm of noise; float32 (N, 3)."""
    g = np.arange(-8.0, 8.0, 0.15)
    x, y = (a.ravel() for a in np.meshgrid(g + cx, g))
    az = math.radians(azimuth_deg)
    z = math.tan(math.radians(slope_deg)) * (math.cos(az) * x + math.sin(az) * y)
    z = z + np.random.default_rng(seed).normal(0.0, 0.02, len(z))
    return np.column_stack([x, y, z]).astype(np.float32)


def _drive(slope_deg, azimuth_deg, wild):
    """Every snapshot of a drive along x over the plane; ``wild``: cloud -> [(u, v, dz)] points at
    (u, v) of the cloud's footprint, dz above the plane."""
    mapper = SlopeMapper(PARAMS)
    snaps = []
    for k in range(CLOUDS):
        cx = 0.4 * k
        xyz = _plane(slope_deg, azimuth_deg, cx, k)
        extra = [(cx + u, v, float(xyz[np.argmin(np.hypot(xyz[:, 0] - cx - u, xyz[:, 1] - v)), 2]) + dz)
                 for u, v, dz in wild.get(k, [])]
        if extra:
            xyz = np.vstack([xyz, np.array(extra, np.float32)])
        snaps.append(mapper.update(xyz, None, Pose(k * 100_000_000, (cx, 0.0, 0.0))))
    return snaps


def _agree(snap) -> None:
    """The layers of one snapshot tell the same story about every cell."""
    lay = snap.layers
    slope, lethal, cost = lay[layers.SLOPE], lay[layers.LETHAL], lay[layers.COST]
    speed, blocked = lay[layers.SPEED_LIMIT], lay[layers.HEADINGS_BLOCKED]
    known = np.isfinite(slope)
    assert np.array_equal(known, lethal != layers.UNKNOWN_U8)
    assert np.array_equal(known, cost != layers.UNKNOWN_COST)
    assert np.array_equal(known, np.isfinite(speed))
    assert np.array_equal(known, blocked != layers.UNKNOWN_U16)
    is_lethal = lethal == 1
    assert np.array_equal(is_lethal, cost == layers.COST_LETHAL)
    assert (speed[is_lethal] == 0).all()
    all_bins = (1 << PARAMS.traverse.heading_bins) - 1
    assert (blocked[is_lethal] == all_bins).all()
    # A free cell can be driven on: the speed table keeps a speed above 0 for every slope.
    assert (speed[known & ~is_lethal] > 0).all()


@settings(max_examples=20, deadline=None)
@given(slope_deg=st.floats(0.0, 14.0), azimuth_deg=st.floats(-180, 180),
       cloud=st.integers(0, CLOUDS - 1),
       points=st.lists(st.tuples(st.floats(-6.5, 6.5), st.floats(-6.5, 6.5), WILD_DZ), min_size=1, max_size=3))
def test_a_few_wild_points_move_no_slope_by_more_than_a_degree_and_the_layers_agree(slope_deg, azimuth_deg, cloud,
                                                                                     points):
    clean = _drive(slope_deg, azimuth_deg, {})
    wild = _drive(slope_deg, azimuth_deg, {cloud: points})
    for snap in wild:
        _agree(snap)
    a, b = clean[-1].layers[layers.SLOPE], wild[-1].layers[layers.SLOPE]
    both = np.isfinite(a) & np.isfinite(b)
    assert np.array_equal(np.isfinite(a), np.isfinite(b))
    assert np.degrees(np.abs(a[both] - b[both])).max() <= 1.0
    assert np.array_equal(clean[-1].layers[layers.LETHAL], wild[-1].layers[layers.LETHAL])
