"""The compiled set split over threads (``compiled.kernels(n)``, ``compute.threads``): the same
bits as the one-thread set and the numpy reference where the split's boundaries fall inside holes
and fill spans, on odd row counts and on one row; a cloud's non-finite and outside points counted
alike; small grids kept on the calling thread; a busy pool or a failing part handled."""

from __future__ import annotations

import os
import threading

import numpy as np
import pytest

from slopemap import compiled
from slopemap.compiled import split
from slopemap.core import fusion, stages
from slopemap.core.kernels import NUMPY
from slopemap.core.mapper import SlopeMapper
from slopemap.core.params import CoreParams, FusionParams, GridParams
from slopemap.core.pose import Pose

compiled.warm_up()


def _same(a, b) -> bool:
    """Equal to the bit (NaN payloads included) and of one dtype and shape."""
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def _split(threads: int = 2):
    return compiled.kernels(threads, min_cells=0)


def _fills_agree(values: np.ndarray, valid: np.ndarray, threads: int, **kw) -> bool:
    ref, ref_valid = stages.fill_holes(values, valid, **kw)
    one, one_valid = compiled.KERNELS.fill_holes(values, valid, **kw)
    many, many_valid = _split(threads).fill_holes(values, valid, **kw)
    return _same(ref, one) and _same(ref, many) and _same(ref_valid, one_valid) and _same(ref_valid, many_valid)


def _ramp(rows: int, cols: int) -> np.ndarray:
    i, j = np.mgrid[0:rows, 0:cols]
    return np.stack([(0.37 * i + 0.11 * j).astype(np.float32), np.sin(0.3 * i * j).astype(np.float32)])


def test_the_ranges_cover_every_index_once_in_order_and_as_even_as_they_come():
    for total in (0, 1, 2, 7, 999, 1000):
        for parts in (1, 2, 3, 5):
            ranges = split.bounds(total, parts)
            assert [i for a, b in ranges for i in range(a, b)] == list(range(total))
            assert len(ranges) == max(1, min(parts, total))
            assert max(b - a for a, b in ranges) - min(b - a for a, b in ranges) <= 1


def test_a_grid_smaller_than_the_threshold_stays_whole():
    threads = split.Threads(2)
    assert threads.ranges(499, 499 * 500) == [(0, 499)]
    assert threads.ranges(500, 500 * 500) == [(0, 250), (250, 500)]
    assert split.ONE.ranges(1000, 10**6) == [(0, 1000)]


def test_one_thread_is_the_serial_set_itself():
    assert compiled.kernels(1) is compiled.KERNELS


def test_zero_threads_is_one_per_core():
    assert compiled.kernels(0).name == compiled.kernels(os.cpu_count() or 1).name


def test_a_negative_thread_count_is_refused():
    with pytest.raises(ValueError, match="threads"):
        compiled.kernels(-1)


def test_every_part_runs_once_and_its_result_comes_in_order():
    ran = []

    def part(k):
        ran.append(k)
        return k * k

    assert split.run(part, [(k,) for k in range(9)], 2) == [k * k for k in range(9)]
    assert sorted(ran) == list(range(9))


def test_the_parts_run_on_the_calling_thread_and_no_more_threads_than_asked():
    idents = split.run(lambda _: (threading.Event().wait(0.01), threading.get_ident())[1], [(k,) for k in range(8)], 2)
    assert threading.get_ident() in idents and len(set(idents)) <= 2


def test_an_error_of_a_part_is_raised_after_every_running_part_has_ended():
    running = []

    def part(k):
        if k == 1:
            raise RuntimeError("part 1")
        running.append(k)
        threading.Event().wait(0.05)
        running.remove(k)

    with pytest.raises(RuntimeError, match="part 1"):
        split.run(part, [(0,), (1,), (2,)], 3)
    assert running == []


@pytest.mark.parametrize("threads", [2, 3])
def test_a_hole_across_the_row_boundary_fills_as_on_one_thread(threads):
    # Known rows at the top and the bottom only: every filled cell of the middle takes its pair from
    # both sides of each boundary, which falls inside the hole.
    values = _ramp(13, 9)
    valid = np.zeros((13, 9), bool)
    valid[[0, 12]] = True
    assert _fills_agree(values, valid, threads, max_cells=12)


@pytest.mark.parametrize("threads", [2, 3])
def test_a_span_along_a_row_across_the_column_boundary_fills_as_on_one_thread(threads):
    values = _ramp(5, 17)
    valid = np.zeros((5, 17), bool)
    valid[:, [0, 16]] = True
    valid[2, 8] = True  # a lone cell at the boundary's column
    assert _fills_agree(values, valid, threads, max_cells=16)


def test_the_second_pass_reads_the_first_pass_fills_across_the_boundary_as_on_one_thread():
    values = _ramp(11, 11)
    valid = np.zeros((11, 11), bool)
    valid[0, 0] = valid[10, 10] = valid[0, 10] = valid[5, 2] = True
    assert _fills_agree(values, valid, 2, max_cells=10, passes=3)


def test_a_reach_that_ends_just_above_the_boundary_fills_as_on_one_thread():
    # Two ranges of 10 rows; row 10, the lower range's first, has known cells max_cells rows up
    # (column 0, a pair with row 14) and max_cells + 1 rows up (column 1, none): the lower range's
    # look above its first row must tell them apart.
    values = _ramp(20, 4)
    valid = np.zeros((20, 4), bool)
    valid[14] = True
    valid[10 - 4, 0] = True
    valid[10 - 5, 1] = True
    filled, now_valid = _split(2).fill_holes(values, valid, max_cells=4, passes=1)
    assert now_valid[10, 0] and not now_valid[10, 1]
    assert _fills_agree(values, valid, 2, max_cells=4, passes=1)


@pytest.mark.parametrize("shape", [(1, 30), (2, 1), (3, 3), (7, 5), (31, 17)])
def test_a_random_grid_of_odd_or_tiny_shape_fills_as_on_one_thread(shape):
    rng = np.random.default_rng(sum(shape))
    values = rng.normal(size=(2, *shape)).astype(np.float32)
    valid = rng.random(shape) < 0.3
    assert _fills_agree(values, valid, 3, max_cells=5)
    assert _fills_agree(values[0], valid, 2, max_cells=5)


def _cloud(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Points over a window of 9 x 7 cells of 0.5 m and beyond it, some NaN or infinite."""
    rng = np.random.default_rng(seed)
    xyz = np.column_stack([rng.uniform(-1.0, 5.5, n), rng.uniform(-1.0, 4.5, n), rng.normal(0, 1, n)])
    rough = rng.uniform(0, 0.1, n)
    xyz[::17, 0] = np.nan
    xyz[5::23, 1] = np.inf
    xyz[7::29, 2] = np.nan
    rough[11::31] = np.nan
    return xyz.astype(np.float32), rough.astype(np.float32)


def _binnings_agree(xyz, rough, shape, threads: int, min_points: int = 1) -> bool:
    kw = dict(origin_ix=0, origin_iy=0, shape=shape, resolution_m=0.5, min_points=min_points)
    ref, one, many = (k.bin_points(xyz, rough, **kw) for k in (NUMPY, compiled.KERNELS, _split(threads)))
    for name in ("height", "valid", "count", "channels", "spread_m"):
        if not (_same(getattr(ref, name), getattr(one, name)) and _same(getattr(ref, name), getattr(many, name))):
            return False
    counts = {(b.points_nonfinite, b.points_outside) for b in (ref, one, many)}
    return len(counts) == 1


@pytest.mark.parametrize("threads", [2, 3, 4])
def test_a_cloud_with_nan_and_outside_points_bins_as_on_one_thread_with_the_same_counts(threads):
    xyz, rough = _cloud(5000, threads)
    assert _binnings_agree(xyz, rough, (7, 9), threads)
    assert _binnings_agree(xyz, None, (7, 9), threads, min_points=2)


def test_a_one_row_grid_bins_as_on_one_thread():
    xyz, rough = _cloud(2000, 1)
    assert _binnings_agree(xyz, rough, (1, 9), 2)


def test_more_threads_than_rows_bin_as_on_one_thread():
    xyz, rough = _cloud(2000, 2)
    assert _binnings_agree(xyz, rough, (2, 9), 5)


def test_a_float64_cloud_that_falls_all_outside_bins_as_on_one_thread():
    xyz, rough = _cloud(500, 3)
    xyz = xyz.astype(np.float64) + 100.0
    assert _binnings_agree(xyz, rough.astype(np.float64), (7, 9), 2)


def test_the_fusion_steps_split_over_threads_give_the_serial_bits():
    rng = np.random.default_rng(4)
    shape = (9, 7)
    vx, vy, mx, my = (rng.normal(size=shape).astype(np.float32) for _ in range(4))
    var, v_new = (rng.uniform(1e-3, 2, shape).astype(np.float32) for _ in range(2))
    known, observed = rng.random(shape) < 0.5, rng.random(shape) < 0.5
    var[~known] = np.nan
    p, many = FusionParams(variance_floor=0.01), _split(3)
    pairs = [(fusion.update_vector((vx, vy), var, known, (mx, my), v_new, observed, p),
              many.update_vector((vx, vy), var, known, (mx, my), v_new, observed, p)),
             (fusion.update_scalar(vx, var, known, mx, v_new, observed, p),
              many.update_scalar(vx, var, known, mx, v_new, observed, p)),
             (fusion.update_vector_and_slope((vx, vy), var, known, (mx, my), v_new, observed, p),
              many.update_vector_and_slope((vx, vy), var, known, (mx, my), v_new, observed, p))]
    assert all(_same(a, b) for ref, got in pairs for a, b in zip(ref, got))


def test_a_large_map_updated_on_two_threads_is_the_serial_map_to_the_bit():
    # Above the threshold, as the service splits it: 500 x 500 cells, a ring scan moving across.
    from slopemap_lab.bench.core import ring_cloud

    params = CoreParams(grid=GridParams(resolution_m=0.1, size_m=50.0))
    xyz, rough = ring_cloud(200_000, 50.0, rings=64)
    serial, threaded = SlopeMapper(params, compiled.KERNELS), SlopeMapper(params, compiled.kernels(2))
    assert split.Threads(2).ranges(params.grid.cells, params.grid.cells ** 2) != [(0, params.grid.cells)]
    for k in range(3):
        pose = Pose(k * 100_000_000, (0.7 * k, -0.4 * k, 2.0))
        a, b = serial.update(xyz, rough, pose), threaded.update(xyz, rough, pose)
        assert a.layers.keys() == b.layers.keys()
        for name in a.layers:
            assert _same(a.layers[name], b.layers[name]), name


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("with_roughness", [False, True])
def test_after_the_warm_up_the_split_set_compiles_nothing(dtype, with_roughness):
    # The split runs the same kernels on parts (and on the pool's threads); the warm-up covers them.
    signatures = {d.__name__: len(d.signatures) for d in compiled._dispatchers()}
    x, y = np.meshgrid(np.arange(-5.0, 5.0, 0.2), np.arange(-5.0, 5.0, 0.2))
    xyz = np.column_stack([x.ravel(), y.ravel(), 0.1 * x.ravel()]).astype(dtype)
    rough = np.zeros(len(xyz), dtype) if with_roughness else None
    mapper = SlopeMapper(CoreParams(grid=GridParams(resolution_m=0.5, size_m=10.0)), _split(2))
    for k in range(2):
        mapper.update(xyz, rough, Pose(k * 100_000_000, (0.0, 0.0, 0.0)))
    assert {d.__name__: len(d.signatures) for d in compiled._dispatchers()} == signatures


def test_a_pool_busy_with_another_caller_leaves_the_parts_to_the_calling_thread():
    # The pool's one thread is held by another split; this one's parts all run here, and it
    # does not wait for the pool to come free.
    release = threading.Event()
    both_held = threading.Barrier(3)

    def hold(_):
        both_held.wait(10)
        release.wait(10)

    other = threading.Thread(target=split.run, args=(hold, [(0,), (1,)], 2))
    other.start()
    try:
        both_held.wait(10)  # the other caller's thread and the pool's
        idents = split.run(lambda _: threading.get_ident(), [(k,) for k in range(4)], 2)
        assert set(idents) == {threading.get_ident()}
        assert other.is_alive()  # returned while the pool was still held
    finally:
        release.set()
        other.join()
