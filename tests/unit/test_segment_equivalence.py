"""The segment package's fast paths give the bits of their first, plain numpy versions.

``reference_passed_under``, ``reference_height_above_ground`` and ``reference_refine_ground`` below
are copies of those versions, kept as the reference: on random clouds (a rolling floor, boxes and
crowns above it, points beyond the ground, no-returns, random labels) the service's functions must return
the same labels and the same heights, bit for bit (NaNs where the reference has them). So must a
raw cloud's passes before the segmentation (the no-returns set to NaN, the finite rows gathered),
against the numpy they replace.
"""

from __future__ import annotations

import concurrent.futures
import math

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from slopemap.compiled import points
from slopemap.segment.height import MAX_CELLS, ground_span, height_above_ground
from slopemap.segment.overhang import PassedUnder, passed_under
from slopemap.segment.refine import Refinement, refine_ground

_AZ, _RBIN, _RMAX = 1024, 0.5, 120.0
_REF_RING = np.array([[1.0, 1.0, 1.0], [1.0, 0.0, 1.0], [1.0, 1.0, 1.0]])
_REF_OFFSETS = ((0, 1), (1, -1), (1, 0), (1, 1),
                (0, 2), (1, -2), (1, 2), (2, -2), (2, -1), (2, 0), (2, 1), (2, 2))
_REF_OFFSET_ROWS = np.array([dr for dr, _ in _REF_OFFSETS])[None, :]
_REF_OFFSET_COLS = np.array([dc for _, dc in _REF_OFFSETS])[None, :]
_WORKER = concurrent.futures.ThreadPoolExecutor(1)


# --- overhang ---

def reference_passed_under(xyz: np.ndarray, candidates: np.ndarray, margin_m: float, min_range_m: float = 0.5) -> np.ndarray:
    """Which ``candidates`` some farther return's ray passed under by more than ``margin_m``.

    Args:
        xyz: float ``(N, 3)``, m, the sensor at the origin, z up (levelled); non-finite rows are
            neither candidates nor rays.
        candidates: bool ``(N,)``, the points to test (the segmentation's ground).
        margin_m: how far below a point a ray must pass, m.
        min_range_m: points nearer than this horizontally are left alone, m.

    Returns:
        bool ``(N,)``: the candidates with free space below them.
    """
    x, y, z = (np.asarray(xyz[:, k], np.float32) for k in range(3))
    r = np.hypot(x, y)
    with np.errstate(invalid="ignore"):
        usable = (r >= min_range_m) & (r < _RMAX) & np.isfinite(z)
    out = np.zeros(len(xyz), bool)
    idx = np.flatnonzero(usable)
    if not candidates[idx].any():
        return out
    ri, zi = r[idx], z[idx]
    a = ((np.arctan2(y[idx], x[idx]) + np.float32(np.pi)) * np.float32(_AZ / (2 * np.pi))).astype(np.int64)
    np.minimum(a, _AZ - 1, out=a)
    bins = int(np.ceil(_RMAX / _RBIN)) + 1
    k = (ri * np.float32(1.0 / _RBIN)).astype(np.int64)
    cell = k * _AZ + a  # range-major: the accumulate below runs over whole rows
    lowest = np.full(bins * _AZ, np.inf, np.float32)
    np.minimum.at(lowest, cell, zi / ri)
    # Suffix minimum along the range: the lowest elevation of every return at least that far; a
    # point reads the range bin after its own (the last holds no point: _RMAX is left out).
    farther = np.minimum.accumulate(lowest.reshape(bins, _AZ)[::-1], axis=0)[::-1].ravel()
    under = farther[cell + _AZ] < (zi - np.float32(margin_m)) / ri
    hit = idx[under]
    out[hit] = candidates[hit]
    return out


# --- height ---

def _ref_finite_rows(xyz: np.ndarray) -> np.ndarray:
    """bool ``(N,)``: rows of ``xyz`` (``(N, 3)``) whose three coordinates are finite.

    Three column tests, not ``np.isfinite(xyz).all(axis=1)``: numpy's reduction along rows of
    three is far slower than the tests themselves, and a cloud is tested more than once.
    """
    return np.isfinite(xyz[:, 0]) & np.isfinite(xyz[:, 1]) & np.isfinite(xyz[:, 2])


def _ref_ground_height_grid(xy_ground: np.ndarray, z_ground: np.ndarray, cell_m: float, pad_cells: int
                       ) -> tuple[np.ndarray, int, int]:
    """Mean ground height per cell over the ground points' bounding box, padded by ``pad_cells``.

    Args:
        xy_ground: float ``(G, 2)``, m; z_ground: float ``(G,)``, m (G >= 1).
        cell_m: cell side, m. pad_cells: cells added round the box (for the fill).

    Returns:
        ``(height (rows, cols) float64 m, NaN where no ground point falls, ix0, iy0)``: cell
        ``[r, c]`` covers ``[(ix0 + c) cell_m, +cell_m) x [(iy0 + r) cell_m, +cell_m)``.
    """
    ij = np.floor(xy_ground / cell_m).astype(np.int64)
    ix0, iy0 = int(ij[:, 0].min()) - pad_cells, int(ij[:, 1].min()) - pad_cells
    cols = int(ij[:, 0].max()) + pad_cells + 1 - ix0
    rows = int(ij[:, 1].max()) + pad_cells + 1 - iy0
    if rows * cols > MAX_CELLS:
        raise ValueError(f"the ground points span {cols} x {rows} cells of {cell_m} m, more than "
                         f"{MAX_CELLS}; use a coarser height cell or a shorter range")
    key = (ij[:, 1] - iy0) * cols + (ij[:, 0] - ix0)
    # A mean, not a median: the segmentation's ground points already lie within a few cm of a
    # plane, and a sort-based median costs as much as the segmentation itself.
    count = np.bincount(key, minlength=rows * cols)
    total = np.bincount(key, weights=z_ground, minlength=rows * cols)
    with np.errstate(invalid="ignore", divide="ignore"):
        height = np.where(count > 0, total / count, np.nan)
    return height.reshape(rows, cols), ix0, iy0


def _ref_fill_from_neighbours(height: np.ndarray, passes: int) -> np.ndarray:
    """``height`` (rows, cols) with NaN cells given the mean of their known 8-neighbours, ``passes``
    times (each pass sees the fills of the one before); cells still without a neighbour stay NaN."""
    h = height.copy()
    for _ in range(passes):
        empty = np.isnan(h)
        if not empty.any():
            break
        known = (~empty).astype(np.float64)
        # Sums over the 8 neighbours (the centre weighs 0), nothing beyond the edge.
        total = cv2.filter2D(np.where(empty, 0.0, h), -1, _REF_RING, borderType=cv2.BORDER_CONSTANT)
        n = cv2.filter2D(known, -1, _REF_RING, borderType=cv2.BORDER_CONSTANT)
        take = empty & (n > 0.5)
        if not take.any():
            break
        h[take] = total[take] / n[take]
    return h


def reference_height_above_ground(xyz: np.ndarray, ground: np.ndarray, *, cell_m: float = 1.0,
                        fill_m: float = 4.0) -> np.ndarray:
    """Height above the local ground of every point, m.

    Args:
        xyz: float ``(N, 3)``, m, z up (any frame in which the ground is roughly level).
        ground: bool ``(N,)``, True for ground points.
        cell_m: side of the ground-height grid, m. fill_m: how far empty cells borrow, m.

    Returns:
        float32 ``(N,)``: 0 on ground points, z less the ground height of the point's cell on the
        others, NaN for non-finite points and where no ground is known within ``fill_m``.
    """
    out = np.full(len(xyz), np.nan, dtype=np.float32)
    out[ground] = 0.0
    if not ground.any():
        return out
    passes = int(math.ceil(fill_m / cell_m))
    g = np.compress(ground, xyz, axis=0)  # a row gather, several times faster than xyz[ground]
    grid, ix0, iy0 = _ref_ground_height_grid(g[:, :2], g[:, 2], cell_m, passes)
    grid = _ref_fill_from_neighbours(grid, passes)
    rows, cols = grid.shape
    other = np.flatnonzero(~ground & _ref_finite_rows(xyz))
    p = np.take(xyz, other, axis=0)
    c = np.floor(p[:, 0] / cell_m).astype(np.int64) - ix0
    r = np.floor(p[:, 1] / cell_m).astype(np.int64) - iy0
    inside = (c >= 0) & (c < cols) & (r >= 0) & (r < rows)
    out[other[inside]] = (p[inside, 2] - grid[r[inside], c[inside]]).astype(np.float32)
    return out


# --- refine ---

class _RefLowestGround:
    """The lowest ground height per cell of a square grid over the ground points.

    Attributes:
        cell_of: int64 ``(G,)``, each ground point's cell (flat index).
        z: float64 ``(G,)``, each ground point's height, m.
        z_min: float64 ``(rows * cols,)``, m, +inf where no ground point falls.
        rows, cols, ix0, iy0: the grid (cell ``[r, c]`` covers
            ``[(ix0 + c) cell_m, +cell_m) x [(iy0 + r) cell_m, +cell_m)``).
    """

    def __init__(self, xyz_ground: np.ndarray, cell_m: float) -> None:
        ij = np.floor(xyz_ground[:, :2] / cell_m).astype(np.int64)
        self.cell_m = cell_m
        self.ix0, self.iy0 = int(ij[:, 0].min()), int(ij[:, 1].min())
        self.cols = int(ij[:, 0].max()) + 1 - self.ix0
        self.rows = int(ij[:, 1].max()) + 1 - self.iy0
        if self.rows * self.cols > MAX_CELLS:
            raise ValueError(f"the ground points span {self.cols} x {self.rows} cells of {cell_m} m, more "
                             f"than {MAX_CELLS}; use a coarser refine cell or a shorter range")
        self.cell_of = (ij[:, 1] - self.iy0) * self.cols + (ij[:, 0] - self.ix0)
        self.z = xyz_ground[:, 2].astype(np.float64)
        self.z_min = np.full(self.rows * self.cols, np.inf)
        np.minimum.at(self.z_min, self.cell_of, self.z)

    def cells(self, xy: np.ndarray) -> np.ndarray:
        """Flat cell index of each point of ``xy`` (float ``(M, 2)``, m); -1 off the grid."""
        ij = np.floor(xy / self.cell_m).astype(np.int64)
        c, r = ij[:, 0] - self.ix0, ij[:, 1] - self.iy0
        inside = (c >= 0) & (c < self.cols) & (r >= 0) & (r < self.rows)
        return np.where(inside, r * self.cols + c, -1)


def _ref_elevated_cells(grid: _RefLowestGround, step_m: float, max_area_m2: float, small_area_m2: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Two bool ``(rows * cols,)`` masks of cells with ground: those of components that step down
    and never up (see module), and those of components no larger than ``small_area_m2``.

    The graph has one node per cell with ground; its edges join cells within two cells whose
    lowest heights differ by at most ``step_m``.
    """
    known = np.flatnonzero(np.isfinite(grid.z_min))
    node_of = np.full(grid.rows * grid.cols, -1, dtype=np.int64)
    node_of[known] = np.arange(len(known))
    r, c = np.divmod(known, grid.cols)
    # Every (cell, offset) pair at once: (K, 12) arrays.
    rr, cc = r[:, None] + _REF_OFFSET_ROWS, c[:, None] + _REF_OFFSET_COLS
    inside = (rr < grid.rows) & (cc >= 0) & (cc < grid.cols)
    nb = np.where(inside, rr * grid.cols + cc, 0)
    hit = inside & (node_of[nb] >= 0)
    a = np.broadcast_to(np.arange(len(known))[:, None], hit.shape)[hit]
    nb = nb[hit]
    b = node_of[nb]
    dz = grid.z_min[nb] - grid.z_min[known[a]]
    linked = np.abs(dz) <= step_m
    # scipy loads with the first raw cloud, not with the configuration that names this package.
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(known)
    graph = coo_matrix((np.ones(int(linked.sum()), dtype=np.int8), (a[linked], b[linked])), shape=(n, n))
    n_comp, comp = connected_components(graph, directed=False)
    # A step between two components: the one below rises to the other, the one above drops to it.
    step = ~linked & (comp[a] != comp[b])
    up, down = step & (dz > 0), step & (dz < 0)  # b above a / b below a
    lower = np.concatenate([comp[a[up]], comp[b[down]]])
    upper = np.concatenate([comp[b[up]], comp[a[down]]])
    rises = np.bincount(lower, minlength=n_comp)
    drops = np.bincount(upper, minlength=n_comp)
    area_m2 = np.bincount(comp, minlength=n_comp) * grid.cell_m ** 2
    top = (drops > 0) & (rises == 0) & (area_m2 <= max_area_m2)
    out = np.zeros((2, grid.rows * grid.cols), dtype=bool)
    out[0, known] = top[comp]
    out[1, known] = (area_m2 <= small_area_m2)[comp]
    return out[0], out[1]



def reference_refine_ground(xyz: np.ndarray, ground: np.ndarray, spec: Refinement) -> tuple[np.ndarray, np.ndarray]:
    """The segmentation's ground labels without elevated tops and object bases, and the heights.

    Args:
        xyz: float32 ``(N, 3)``, m, z up (the sensor frame); non-finite points are never ground.
        ground: bool ``(N,)``, the segmentation's labels.
        spec: the grid, the step, the areas and tolerances of the refinement.

    Returns:
        ``(ground bool (N,), height_above_ground_m float32 (N,))``: a subset of ``ground``, and
        the heights as :func:`~slopemap.segment.height.height_above_ground` gives them from it.
    """
    cell_m, step_m, base_tol_m, obstacle_min_m = spec.cell_m, spec.step_m, spec.base_tol_m, spec.obstacle_min_m
    height_cell_m, height_fill_m = spec.height_cell_m, spec.height_fill_m
    ground = ground.copy()
    if not ground.any():
        return ground, reference_height_above_ground(xyz, ground, cell_m=height_cell_m, fill_m=height_fill_m)
    g = np.flatnonzero(ground)
    grid = _RefLowestGround(np.take(xyz, g, axis=0), cell_m)  # take: a row gather, faster than xyz[g]
    top, small = _ref_elevated_cells(grid, step_m, spec.max_area_m2, spec.small_area_m2)
    z = grid.z
    # One cell holds one ground: what lies a step above its lowest point is a top's edge over it.
    ground[g[top[grid.cell_of] | (z > grid.z_min[grid.cell_of] + step_m)]] = False
    # Heights above the ground that small components do not take part in: a fragment of a top
    # with nothing seen round it (a far roof's few points) floats above it.
    fragment = np.zeros(len(xyz), dtype=bool)
    fragment[g] = small[grid.cell_of] & ground[g]
    hag = reference_height_above_ground(xyz, ground & ~fragment, cell_m=height_cell_m, fill_m=height_fill_m)
    with np.errstate(invalid="ignore"):
        floating = fragment & (hag > np.float32(step_m))
        ground &= ~floating
        # A canopy over the floor stands on nothing there: only what is in the way has a base.
        tall = ~ground & (hag >= np.float32(obstacle_min_m)) & (hag <= np.float32(spec.obstacle_max_m))
    # Object bases: in a cell holding an obstacle point, the ground points above base_tol_m over
    # the cell's lowest go (a top's cells held only their own points: the lowest is unchanged).
    cells = grid.cells(np.compress(tall, xyz[:, :2], axis=0))
    occupied = np.zeros(grid.rows * grid.cols, dtype=bool)
    occupied[cells[cells >= 0]] = True
    cell_of = grid.cell_of
    base = ground[g] & occupied[cell_of] & (z > grid.z_min[cell_of] + base_tol_m)
    ground[g[base]] = False
    if base.any() or fragment.any():
        # Again from the labels returned: bases lift the ground under a low object enough to hide
        # it, and the fragments that stay ground are ground for their neighbours.
        hag = reference_height_above_ground(xyz, ground, cell_m=height_cell_m, fill_m=height_fill_m)
    return ground, hag


# --- random clouds ---


def _cloud(seed: int, n: int, extent_m: float, nan_share: float) -> tuple[np.ndarray, np.ndarray]:
    """float32 ``(n, 3)`` points round a sensor at the origin and bool labels: a rolling floor
    (with steps), boxes and crowns over it, some no-returns; the labels mostly the floor's."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-extent_m, extent_m, (n, 2))
    floor = 0.3 * np.sin(xy[:, 0] / 3.0) + 0.2 * np.cos(xy[:, 1] / 2.0) - 0.7
    floor += np.where(xy[:, 0] > extent_m / 3, 0.6, 0.0)  # a step
    z = floor + rng.normal(0.0, 0.03, n)
    kind = rng.integers(0, 6, n)
    up = kind == 1  # object sides and tops
    z[up] += rng.uniform(0.1, 3.0, int(up.sum()))
    crown = kind == 2
    z[crown] += rng.uniform(2.0, 6.0, int(crown.sum()))
    xyz = np.column_stack([xy, z]).astype(np.float32)
    # Exact cell edges and repeated points, where floors and ties decide.
    edges = rng.random(n) < 0.05
    xyz[edges, :2] = np.round(xyz[edges, :2] / 0.3) * np.float32(0.3)
    if n:
        xyz[rng.random(n) < 0.02] = xyz[0]
    signed_zero = rng.random(n) < 0.02  # heights of 0 and -0 tied in a cell
    xyz[signed_zero, 2] = np.where(rng.random(int(signed_zero.sum())) < 0.5, np.float32(-0.0), np.float32(0.0))
    ground = (kind >= 3) | (rng.random(n) < 0.3)
    far = rng.random(n) < 0.05  # beyond the ground's grid
    xyz[far, :2] *= np.float32(4.0)
    ground[far] = False
    xyz[rng.random(n) < nan_share] = np.nan
    return xyz, ground


_clouds = st.builds(_cloud, seed=st.integers(0, 2**32 - 1), n=st.integers(0, 3000),
                    extent_m=st.sampled_from([0.4, 3.0, 12.0, 40.0]), nan_share=st.sampled_from([0.0, 0.1]))


def _same(a: np.ndarray, b: np.ndarray) -> None:
    assert a.dtype == b.dtype and a.shape == b.shape
    assert a.tobytes() == b.tobytes()  # bit for bit, NaNs too


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # a return at the origin, min_range_m 0, divides by 0
@settings(max_examples=150, deadline=None)
@given(cloud=_clouds, margin_m=st.sampled_from([0.0, 0.2, 0.5]), min_range_m=st.sampled_from([0.0, 0.5, 2.0]))
def test_passed_under_gives_the_references_labels(cloud, margin_m, min_range_m):
    xyz, ground = cloud
    ref = reference_passed_under(xyz, ground, margin_m, min_range_m)
    _same(passed_under(xyz, ground, margin_m, min_range_m), ref)
    # Started before the labels are known, here and on another thread, as a segmenter runs it.
    _same(PassedUnder(xyz, margin_m, min_range_m).of(ground), ref)
    _same(PassedUnder(xyz, margin_m, min_range_m, executor=_WORKER).of(ground), ref)


@settings(max_examples=150, deadline=None)
@given(cloud=_clouds, cell_m=st.sampled_from([0.3, 1.0, 2.5, np.float64(0.7)]), fill_m=st.sampled_from([0.0, 1.0, 4.0]),
       dtype=st.sampled_from([np.float32, np.float64, np.float16]), strided=st.booleans())
def test_height_above_ground_gives_the_references_heights(cloud, cell_m, fill_m, dtype, strided):
    xyz, ground = cloud
    xyz = xyz.astype(dtype)
    ground = ground & np.isfinite(xyz).all(axis=1)  # ground points are finite (the segmentation's)
    if strided:  # a view of a wider record, read-only as a decoded message is
        xyz = np.column_stack([xyz, np.zeros(len(xyz), dtype)])[:, :3]
        xyz.setflags(write=False)
    ref = reference_height_above_ground(xyz, ground, cell_m=cell_m, fill_m=fill_m)
    _same(height_above_ground(xyz, ground, cell_m=cell_m, fill_m=fill_m), ref)
    # Over the span of more ground than these points (the labels before their refinement).
    more = ground | (np.isfinite(xyz).all(axis=1) & (np.arange(len(xyz)) % 7 == 0))
    span = ground_span(xyz, more, cell_m)
    if span is not None:
        _same(height_above_ground(xyz, ground, cell_m=cell_m, fill_m=fill_m, span=span), ref)


@settings(max_examples=150, deadline=None)
@given(cloud=_clouds, cell_m=st.sampled_from([0.3, 0.5, np.float64(0.4)]), as64=st.booleans(), step_m=st.sampled_from([0.2, 0.5]),
       max_area_m2=st.sampled_from([2.0, 30.0]), small_area_m2=st.sampled_from([0.0, 0.5]),
       obstacle_max_m=st.sampled_from([np.inf, 2.0]), height_cell_m=st.sampled_from([1.0, np.float64(0.7)]))
def test_refine_ground_gives_the_references_labels_and_heights(cloud, cell_m, as64, step_m, max_area_m2,
                                                               small_area_m2, obstacle_max_m, height_cell_m):
    xyz, ground = cloud
    if as64:
        xyz = xyz.astype(np.float64)
    spec = Refinement(cell_m=cell_m, step_m=step_m, max_area_m2=max_area_m2, small_area_m2=small_area_m2,
                      base_tol_m=0.05, obstacle_min_m=0.3, height_cell_m=height_cell_m, height_fill_m=4.0,
                      obstacle_max_m=obstacle_max_m)
    ground = ground & np.isfinite(xyz).all(axis=1)  # the segmentation never calls a non-finite point ground
    labels, hag = refine_ground(xyz, ground, spec)
    ref_labels, ref_hag = reference_refine_ground(xyz, ground, spec)
    _same(labels, ref_labels)
    _same(hag, ref_hag)


# --- a raw cloud's passes before the segmentation ---


def _with_no_returns(xyz: np.ndarray, seed: int, strided: bool) -> np.ndarray:
    """``xyz`` with some rows (0, 0, 0), -0 in places, and some with one or two zeros only; a
    read-only view of a wider record when ``strided``, as a decoded message is."""
    rng = np.random.default_rng(seed)
    xyz = xyz.copy()
    n = len(xyz)
    xyz[rng.random(n) < 0.1] = 0.0
    xyz[rng.random(n) < 0.05] = np.float32(-0.0)
    partial = rng.random((n, 3)) < 0.05
    xyz[partial] = 0.0
    if strided:
        xyz = np.column_stack([xyz, np.ones(n, np.float32)])[:, :3]
        xyz.setflags(write=False)
    return xyz


@settings(max_examples=150, deadline=None)
@given(cloud=_clouds, seed=st.integers(0, 2**32 - 1), strided=st.booleans())
def test_no_returns_are_set_to_nan_as_numpy_did(cloud, seed, strided):
    xyz = _with_no_returns(cloud[0], seed, strided)
    no_return = (xyz[:, 0] == 0) & (xyz[:, 1] == 0) & (xyz[:, 2] == 0)
    ref = np.where(no_return[:, None], np.float32(np.nan), xyz) if no_return.any() else xyz
    seen = np.empty((len(xyz), 3), np.float32)
    assert points.nan_no_returns(xyz, seen, True) == int(no_return.sum())
    _same(seen, np.ascontiguousarray(ref, np.float32))
    # In place, as on the levelled points.
    seen = np.array(xyz, np.float32, order="C")
    assert points.nan_no_returns(xyz, seen, False) == int(no_return.sum())
    _same(seen, np.ascontiguousarray(ref, np.float32))


@settings(max_examples=150, deadline=None)
@given(cloud=_clouds, seed=st.integers(0, 2**32 - 1), strided=st.booleans())
def test_finite_rows_are_gathered_as_numpy_did(cloud, seed, strided):
    infinite = cloud[0].copy()
    infinite[np.random.default_rng(seed).random(len(infinite)) < 0.05, 1] = np.inf
    xyz = _with_no_returns(infinite, seed, strided)
    finite = np.isfinite(xyz[:, 0]) & np.isfinite(xyz[:, 1]) & np.isfinite(xyz[:, 2])
    ref_rows = np.flatnonzero(finite)
    rows, out = np.empty(len(xyz), np.int64), np.empty((len(xyz), 3), np.float32)
    m = points.finite_compact(xyz, rows, out)
    _same(rows[:m], ref_rows)
    _same(out[:m], np.take(xyz, ref_rows, axis=0))


@settings(max_examples=20, deadline=None)
@given(cloud=_clouds, seed=st.integers(0, 2**32 - 1))
def test_patchwork_segmenter_gives_the_labels_of_its_plain_steps(cloud, seed):
    """The segmenter's compiled gather and its overhang test on another thread against the steps
    they replace: numpy's gather of the finite rows for the binding, the test after it."""
    from slopemap.segment import SegmentationParams
    from slopemap.segment.base import finish
    from slopemap.segment.patchwork import PatchworkSegmenter

    xyz = _with_no_returns(cloud[0], seed, strided=False)
    xyz[(xyz[:, 0] == 0) & (xyz[:, 1] == 0) & (xyz[:, 2] == 0)] = np.nan
    params = SegmentationParams(min_range_m=0.5)
    seg = PatchworkSegmenter(params).segment(xyz, 1.0)
    plain = PatchworkSegmenter(params)
    rows = np.flatnonzero(np.isfinite(xyz[:, 0]) & np.isfinite(xyz[:, 1]) & np.isfinite(xyz[:, 2]))
    ground = np.zeros(len(xyz), bool)
    if len(rows) >= 3:
        est = plain._estimator(1.0)
        est.estimateGround(np.take(xyz, rows, axis=0))
        ground[rows[np.asarray(est.getGroundIndices(), np.int64).ravel()]] = True
    ref = finish(xyz, ground, params, plain.method)
    _same(seg.ground, ref.ground)
    _same(seg.height_above_ground_m, ref.height_above_ground_m)
    assert seg.refined_off == ref.refined_off


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), rows=st.integers(1, 40), cols=st.integers(1, 40),
       empty_share=st.sampled_from([0.3, 0.8, 0.97]), offset_m=st.sampled_from([0.0, -0.7, 1e3]),
       passes=st.integers(0, 5))
def test_ground_grid_is_filled_as_opencv_filled_it(seed, rows, cols, empty_share, offset_m, passes):
    """The compiled mean and fill of the heights' grid against numpy's mean and OpenCV's fill."""
    from slopemap.compiled import heights

    rng = np.random.default_rng(seed)
    count = np.where(rng.random(rows * cols) < empty_share, 0, rng.integers(1, 9, rows * cols))
    total = (rng.normal(offset_m, 2.0, rows * cols) * count).astype(np.float64)
    total[rng.random(rows * cols) < 0.05] = -0.0  # signed zeros in the sums
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(count > 0, total / count, np.nan).reshape(rows, cols)
    grid = np.empty((rows, cols), np.float64)
    heights.filled_means(count, total, passes, grid)
    _same(grid, _ref_fill_from_neighbours(mean, passes))


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(0, 500), dtype=st.sampled_from([np.int32, np.int64]),
       off=st.sampled_from([None, -1, 0]))
def test_ground_indices_are_marked_as_numpy_marked_them(seed, n, dtype, off):
    """Patchwork++'s ground indices into the finite rows, marked in the cloud's mask; refused,
    as the range check refused them, when one is outside the rows."""
    rng = np.random.default_rng(seed)
    rows = np.flatnonzero(rng.random(n) < 0.8)
    idx = rng.integers(0, max(len(rows), 1), rng.integers(0, len(rows) + 1)).astype(dtype)
    if off is not None and len(idx):
        idx[rng.integers(0, len(idx))] = off if off < 0 else len(rows)
    mask = np.zeros(n, bool)
    ok = points.mark_rows(rows, idx, mask)
    inside = not idx.size or (idx.min() >= 0 and idx.max() < len(rows))
    assert ok == inside
    if inside:
        ref = np.zeros(n, bool)
        ref[rows[idx.astype(np.int64)]] = True
        _same(mask, ref)


def test_the_ground_rows_come_with_their_cells_as_numpy_floors_them_a_point_below_an_edge_included():
    from slopemap.compiled import components

    edge = np.float32(0.3) * np.float32(7)
    xyz = np.array([[np.nextafter(edge, np.float32(0)), -edge, 1.0], [5.0, 5.0, 0.0], [edge, 0.1, -1.0]], np.float32)
    ground = np.array([True, False, True])
    rows, ix, iy = (np.empty(3, np.int64) for _ in range(3))
    n = components.ground_rows(xyz, ground, np.float32(0.3), np.float32(1.0), rows, ix, iy, np.empty(8, np.int64))
    cells = np.floor(xyz[ground, :2] / np.float32(0.3)).astype(np.int64)
    assert n == 2 and rows[:n].tolist() == [0, 2]
    assert ix[:n].tolist() == cells[:, 0].tolist() and iy[:n].tolist() == cells[:, 1].tolist()

def test_ground_indices_marked_in_a_mask_with_rows_set_already_keep_those_rows():
    rows = np.array([0, 2, 3, 5, 8], np.int64)
    mask = np.zeros(9, bool)
    mask[[1, 3]] = True
    assert points.mark_rows(rows, np.array([4, 0, 4], np.int32), mask)
    assert np.flatnonzero(mask).tolist() == [0, 1, 3, 8]


@settings(max_examples=150, deadline=None)
@given(cloud=_clouds, seed=st.integers(0, 2**32 - 1), strided=st.booleans(), as64=st.booleans())
def test_rows_are_gathered_as_numpy_compress_gathered_them(cloud, seed, strided, as64):
    xyz = _with_no_returns(cloud[0], seed, strided)
    if as64:
        xyz = xyz.astype(np.float64)
    mask = np.random.default_rng(seed).random(len(xyz)) < 0.6
    _same(points.rows_where(mask, xyz), np.compress(mask, xyz, axis=0))
