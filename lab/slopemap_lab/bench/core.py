"""Benchmarks of the numeric core: every stage, the whole update with the compiled loops (the
service's default, ``compute.kernels = "compiled"``) and with the numpy reference, a binning
floor, and the cost of the traverse layers (on versus off, and on a steep worst case).
Every stage of the update, and every part of the rest, carries its ``share`` of the whole update.

The floor is the least any numpy implementation must do with the points: cell indices and a
``np.bincount`` of heights. Ratios to it are stable across machines and load; the absolute
milliseconds are not. ``core.rest`` is the update less its timed stages: the lethal and cost
layers, the roughness gradient, the traverse layers and the snapshot.
"""

from __future__ import annotations

import dataclasses
import math
import statistics

import cv2
import numpy as np

from slopemap import compiled
from slopemap_lab.bench.common import Result, summarise, time_interleaved, timed
from slopemap.core import assemble, fusion, grid, layers, lethal, stages
from slopemap.core.kernels import NUMPY
from slopemap.core.mapper import SlopeMapper
from slopemap.core.params import CoreParams, GridParams, TraverseParams
from slopemap.core.pose import Pose


def ring_cloud(n_points: int, size_m: float, *, rings: int = 64, seed: int = 0,
               slope_deg: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    """``n_points`` ground points on ``rings`` concentric rings over a tilted plane, with roughness.

    Ring spacing grows with range like a spinning LiDAR's on a 2 m mount, so the hole fill has
    real work; rings reach to just inside the window. Returns ``(xyz (N, 3) float32,
    roughness (N,) float32)``.
    """
    rng = np.random.default_rng(seed)
    elev = np.radians(np.linspace(-25.0, -1.5, rings))
    ranges = np.minimum(2.0 / np.tan(-elev), size_m * 0.48)
    per_ring = n_points // rings
    az = rng.uniform(-math.pi, math.pi, (rings, per_ring))
    rad = ranges[:, None] + rng.normal(0.0, 0.02, (rings, per_ring))
    x, y = (rad * np.cos(az)).ravel(), (rad * np.sin(az)).ravel()
    z = math.tan(math.radians(slope_deg)) * x + rng.normal(0.0, 0.02, x.size)
    xyz = np.column_stack([x, y, z]).astype(np.float32)
    rough = rng.uniform(0.0, 0.1, x.size).astype(np.float32)
    return xyz, rough


def floor_binning(xyz: np.ndarray, resolution_m: float, cells: int) -> np.ndarray:
    """The floor: indices of the points in a centred window and a bincount of their heights."""
    half = cells // 2
    ix = np.floor(xyz[:, 0] / resolution_m).astype(np.int64) + half
    iy = np.floor(xyz[:, 1] / resolution_m).astype(np.int64) + half
    keep = (ix >= 0) & (ix < cells) & (iy >= 0) & (iy < cells)
    flat = (iy * cells + ix)[keep]
    count = np.bincount(flat, minlength=cells * cells)
    return np.bincount(flat, weights=xyz[keep, 2], minlength=cells * cells) / np.maximum(count, 1)


def mapper_instant(mapper: SlopeMapper, xyz: np.ndarray, rough: np.ndarray, pose: Pose):
    """The instantaneous map of one cloud as ``mapper``'s update makes it (window at ``pose``)."""
    from slopemap.core.instant import bin_cloud, instant_map

    p = mapper.params
    ix0, iy0 = grid.centred_origin(float(pose.position[0]), float(pose.position[1]), p.grid.resolution_m,
                                   p.grid.cells)
    binned = bin_cloud(xyz, rough, ix0, iy0, p, mapper.kernels)
    spikes = stages.spike_cells(binned.height, binned.valid, p.instant.spike_max_m,
                                candidates_of=mapper.kernels.spike_candidates,
                                verdicts_of=mapper.kernels.spike_verdicts) \
        | stages.mixed_cells(binned, p.instant.spike_max_m)
    return instant_map(stages.without_cells(binned, spikes), None, p, mapper.kernels)


def _fused_of(mapper: SlopeMapper, instant):
    """The fused slope and roughness of ``mapper``'s state after one more fusion of ``instant``."""
    from slopemap.core.fuse import fuse_roughness, fuse_slope

    p, state = mapper.params, mapper.state
    dist = grid.cell_distances(state.origin_ix, state.origin_iy, instant.valid.shape, p.grid.resolution_m, 0.0, 0.0)
    v_new = fusion.measurement_variance(dist, p.fusion)
    _, slope = fuse_slope(state, instant, v_new, instant.grad_ok, p.fusion, mapper.kernels)
    _, rough = fuse_roughness(state, instant, dist, v_new, p.fusion, p.grid.resolution_m, mapper.kernels)
    return slope, rough


def _case(n_points: int, rings: int, resolution_m: float, size_m: float, repeats: int,
          target_ratio: float | None, target_ms: float | None) -> list[Result]:
    params = CoreParams(grid=GridParams(resolution_m=resolution_m, size_m=size_m))
    cells = params.grid.cells
    tag = f"{n_points // 1000}k pts, {cells}x{cells}"
    xyz, rough = ring_cloud(n_points, size_m, rings=rings)
    pose = Pose(0, (0.0, 0.0, 2.0))
    compiled.warm_up()
    mappers = {"compiled": SlopeMapper(params, compiled.KERNELS), "numpy": SlopeMapper(params, NUMPY)}
    for m in mappers.values():
        for _ in range(5):  # a map with history, as in steady state
            m.update(xyz, rough, pose)
    mapper = mappers["compiled"]
    ix0, iy0 = grid.centred_origin(0.0, 0.0, resolution_m, cells)
    shape = (cells, cells)

    # The floor and both updates are timed in turn, so their ratios see one load.
    paired = time_interleaved({"floor": lambda: floor_binning(xyz, resolution_m, cells),
                               **{k: (lambda m=m: m.update(xyz, rough, pose)) for k, m in mappers.items()}},
                              repeats=repeats)
    floor = summarise(f"core.floor_bincount[{tag}]", paired["floor"])
    out = [floor]

    def bin_(kernels=NUMPY):
        return kernels.bin_points(xyz, rough, origin_ix=ix0, origin_iy=iy0, shape=shape, resolution_m=resolution_m)

    binned = bin_()
    channels = np.stack([binned.height, binned.roughness])
    max_cells = int(params.instant.hole_fill_max_m / resolution_m)
    filled, valid = stages.fill_holes(channels, binned.valid, max_cells=max_cells)
    height = stages.smooth_masked(filled[0], valid)
    gx, gy, ok = stages.gradient(height, valid, resolution_m)
    slope, direction = stages.slope_and_direction(gx, gy)
    dist = grid.cell_distances(ix0, iy0, shape, resolution_m, 0.0, 0.0)
    v_new = fusion.measurement_variance(dist, params.fusion)
    state = mapper.state
    cand = slope > math.radians(params.lethal.lethal_slope_deg)
    k = compiled.KERNELS

    def fuse(kernels):  # the gradient's update with its slope, as the update runs it
        return kernels.update_vector_and_slope((state["grad_x"], state["grad_y"]), state["grad_var"],
                                               state["grad_known"], (gx, gy), v_new, ok, params.fusion)

    def fuse_roughness(kernels):
        return kernels.update_scalar(state["roughness"], state["roughness_var"], state["roughness_known"],
                                     binned.roughness, v_new, binned.valid, params.fusion)

    # (name, numpy reference, compiled twin or None); the compiled column is what the service runs.
    stage_fns = {
        "bin": (bin_, lambda: bin_(k)),
        "spike_test": (lambda: stages.spike_cells(binned.height, binned.valid, params.instant.spike_max_m),
                       lambda: stages.spike_cells(binned.height, binned.valid, params.instant.spike_max_m,
                                                  candidates_of=k.spike_candidates,
                                                  verdicts_of=k.spike_verdicts)),
        "fill_holes": (lambda: stages.fill_holes(channels, binned.valid, max_cells=max_cells),
                       lambda: k.fill_holes(channels, binned.valid, max_cells=max_cells)),
        "smooth": (lambda: stages.smooth_masked(filled[0], valid), None),
        "sobel": (lambda: stages.gradient(height, valid, resolution_m), None),
        "fuse_vector_and_slope": (lambda: fuse(NUMPY), lambda: fuse(k)),
        "fuse_roughness": (lambda: fuse_roughness(NUMPY), lambda: fuse_roughness(k)),
        "fuse_angle(paper)": (lambda: fusion.update_angle(state["grad_x"], state["grad_var"], state["grad_known"],
                                                          direction, v_new, ok, params.fusion), None),
        "morphology": (lambda: lethal.open_close(cand, params.lethal.kernel_cells(resolution_m)), None),
        "move_window": (lambda: state.moved_to(state.origin_ix + 3, state.origin_iy - 2), None),
    }
    in_update = ("bin", "spike_test", "fill_holes", "smooth", "sobel", "fuse_vector_and_slope", "fuse_roughness",
                 "morphology")
    # The rest of the update, part by part, on the last update's own arrays (as the mapper runs them).
    instant = mapper_instant(mapper, xyz, rough, pose)
    slope, rough_f = _fused_of(mapper, instant)
    lethal_m = assemble.lethal_map(slope, rough_f, params.lethal, resolution_m, mapper.kernels)
    kernel_cells = params.lethal.kernel_cells(resolution_m)
    rest_fns = {
        "variance": lambda: fusion.measurement_variance(
            grid.cell_distances(ix0, iy0, shape, resolution_m, 0.0, 0.0), params.fusion),
        "roughness_gradient": lambda: stages.gradient(rough_f.value, rough_f.known, resolution_m),
        "lethal_and_cost": lambda: assemble.lethal_map(slope, rough_f, params.lethal, resolution_m, mapper.kernels),
        "traverse": lambda: assemble.traverse_layers(slope, rough_f, lethal_m, params.traverse, kernel_cells,
                                                     mapper.kernels),
        "snapshot": lambda: assemble.snapshot_layers(instant, slope, rough_f, lethal_m, {}, slope.known),
    }
    stage_ms = 0.0
    for name, (ref, twin) in stage_fns.items():
        ref_result = timed(f"core.{name}[{tag}]", ref, repeats=repeats, baseline=floor)
        out.append(ref_result)
        if twin is not None:
            twin_result = timed(f"core.{name}[{tag}, compiled]", twin, repeats=repeats, baseline=floor)
            twin_result = dataclasses.replace(twin_result, extra={
                "x_numpy": round(twin_result.median_ms / ref_result.median_ms, 2)})
            out.append(twin_result)
        if name in in_update:
            stage_ms += (twin_result if twin is not None else ref_result).median_ms
    target = " ".join(filter(None, [f"<= {target_ratio} x floor" if target_ratio else "",
                                    f"<= {target_ms} ms" if target_ms else ""]))
    state_bytes = mapper.state.nbytes
    snap_bytes = sum(a.nbytes for a in mapper.snapshot.layers.values())
    threads = cv2.getNumThreads()
    update = summarise(f"core.update[{tag}]", paired["compiled"], baseline=floor, target=target,
                       kernels="compiled", state_mb=round(state_bytes / 2**20, 1),
                       snapshot_mb=round(snap_bytes / 2**20, 1), opencv_threads=threads)
    out.append(update)
    out.append(summarise(f"core.update[{tag}, numpy kernels]", paired["numpy"], baseline=floor, kernels="numpy"))
    rest_ms = update.median_ms - stage_ms
    out.append(Result(f"core.rest[{tag}]", rest_ms, None, floor.name, rest_ms / floor.median_ms, "",
                      {"what": "the update less its timed stages (compiled where the service runs them): lethal, "
                               "cost, roughness gradient, traverse, snapshot", "share": round(rest_ms / update.median_ms, 3)}))
    for name, fn in rest_fns.items():  # what the rest is made of, each a share of the whole update
        part = timed(f"core.rest.{name}[{tag}]", fn, repeats=repeats, baseline=floor)
        out.append(dataclasses.replace(part, extra={"share": round(part.median_ms / update.median_ms, 3)}))
    for r in out:  # each timed stage of the update as a share of it (the compiled twin where one runs)
        base = r.name.split("[")[0].removeprefix("core.")
        if base in in_update and (r.name.endswith(", compiled]") or stage_fns[base][1] is None):
            r.extra["share"] = round(r.median_ms / update.median_ms, 3)
    # The same update with OpenCV's default of one thread per core (``compute.threads = 0``).
    cv2.setNumThreads(-1)
    try:
        wide = time_interleaved({"floor": lambda: floor_binning(xyz, resolution_m, cells),
                                 "update": lambda: mapper.update(xyz, rough, pose)}, repeats=max(3, repeats // 3))
        all_cores = cv2.getNumThreads()
    finally:
        cv2.setNumThreads(threads)
    floor_wide = summarise(f"core.floor_bincount[{tag}, same run as all cores]", wide["floor"])
    out += [floor_wide, summarise(f"core.update[{tag}, OpenCV on all cores]", wide["update"], baseline=floor_wide,
                                  opencv_threads=all_cores)]
    out += two_threads(tag, params, xyz, rough, repeats, update,
                       {"bin": lambda kernels: bin_(kernels),
                        "fill_holes": lambda kernels: kernels.fill_holes(channels, binned.valid, max_cells=max_cells),
                        "fuse_vector_and_slope": fuse, "fuse_roughness": fuse_roughness})
    return out + traverse_cost(tag, xyz, rough, params, repeats)


def two_threads(tag: str, params: CoreParams, xyz: np.ndarray, rough: np.ndarray, repeats: int,
                one: Result, stages_of: dict) -> list[Result]:
    """The update as ``compute.threads = 2`` runs it (the compiled loops split over two threads,
    OpenCV on two), timed in turn with a floor of its own; ``x_one_thread`` is its ratio to that
    floor over ``one``'s (the one-thread update's) to its own. Then the split stages, each with its
    time over the one-thread stage's, timed in turn with it (``x_one_thread``).

    ``stages_of`` maps a stage's name to a function of the kernel set that runs it."""
    pose = Pose(0, (0.0, 0.0, 2.0))
    kernels = compiled.kernels(2)
    mapper = SlopeMapper(params, kernels)
    for _ in range(5):  # a map with history, as in steady state
        mapper.update(xyz, rough, pose)
    previous = cv2.getNumThreads()
    cv2.setNumThreads(2)
    try:
        paired = time_interleaved({"floor": lambda: floor_binning(xyz, params.grid.resolution_m, params.grid.cells),
                                   "update": lambda: mapper.update(xyz, rough, pose)}, repeats=repeats)
        staged = {name: time_interleaved({"one": lambda f=f: f(compiled.KERNELS), "two": lambda f=f: f(kernels)},
                                         repeats=repeats) for name, f in stages_of.items()}
    finally:
        cv2.setNumThreads(previous)
    floor = summarise(f"core.floor_bincount[{tag}, same run as compute.threads=2]", paired["floor"])
    two = summarise(f"core.update[{tag}, compute.threads=2]", paired["update"], baseline=floor,
                    target="<= 2.0 x floor", kernels=kernels.name, opencv_threads=2)
    two.extra["x_one_thread"] = round(two.ratio / one.ratio, 2)
    out = [floor, two]
    for name, times in staged.items():
        split = summarise(f"core.{name}[{tag}, compiled on 2 threads]", times["two"], baseline=floor,
                          one_thread_ms=round(statistics.median(times["one"]), 2),
                          x_one_thread=round(statistics.median(times["two"]) / statistics.median(times["one"]), 2))
        split.extra["share"] = round(split.median_ms / two.median_ms, 3)
        out.append(split)
    return out


def traverse_cost(tag: str, xyz: np.ndarray, rough: np.ndarray, params: CoreParams, repeats: int, *,
                  target: str = "traverse adds <= 15 % of the update") -> list[Result]:
    """The update with the traverse layers (headings_blocked, speed_limit) on and off, timed in turn.

    The ratio is on / off; ``added_ms`` is the median of the per-round differences, which sees
    one load per pair.
    """
    pose = Pose(0, (0.0, 0.0, 2.0))
    k = compiled.KERNELS  # as the service runs
    mappers = {"off": SlopeMapper(dataclasses.replace(params, traverse=TraverseParams(enabled=False)), k),
               "on": SlopeMapper(dataclasses.replace(params, traverse=dataclasses.replace(params.traverse,
                                                                                          enabled=True)), k)}
    for mapper in mappers.values():
        for _ in range(5):  # a map with history, as in steady state
            mapper.update(xyz, rough, pose)
    paired = time_interleaved({k: (lambda m=m: m.update(xyz, rough, pose)) for k, m in mappers.items()},
                              repeats=repeats)
    off = summarise(f"core.update[{tag}, traverse off]", paired["off"])
    added_ms = statistics.median(a - b for a, b in zip(paired["on"], paired["off"]))
    blocked = mappers["on"].snapshot.layers[layers.HEADINGS_BLOCKED]
    partly = int(np.count_nonzero((blocked != 0) & (blocked != layers.UNKNOWN_U16)))
    return [off, summarise(f"core.update[{tag}, traverse on]", paired["on"], baseline=off,
                           target=target, added_ms=round(added_ms, 2),
                           cells_some_heading_blocked=partly)]


def traverse_worst_case(slope_deg: float, repeats: int) -> list[Result]:
    """The traverse cost on a steep plane at 1M points: steeper than the 15 deg roll limit, so every
    known cell exceeds in some headings. Under the lethal slope (16.7 deg) all of them take the
    per-heading test and morphology, the worst case; above it most are lethal and skip it.
    No target: the figure is for the reader."""
    params = CoreParams(grid=GridParams(resolution_m=0.1, size_m=100.0))
    xyz, rough = ring_cloud(1_000_000, 100.0, rings=128, slope_deg=slope_deg)
    return traverse_cost(f"1000k pts, 1000x1000, {slope_deg:g} deg plane", xyz, rough, params, repeats, target="")


def run(*, quick: bool = False) -> list[Result]:
    """Every case with OpenCV's threads as the service sets them by default (``compute.threads``)."""
    from slopemap.config import ComputeSection

    previous = cv2.getNumThreads()
    cv2.setNumThreads(ComputeSection().threads or -1)
    try:
        return _run(quick)
    finally:
        cv2.setNumThreads(previous)


def _run(quick: bool) -> list[Result]:
    repeats_small, repeats_large = (10, 3) if quick else (60, 15)
    # A 64-ring sensor's scan on the paper's map; a 128-ring sensor's on a fine, large one.
    results = _case(100_000, 64, 0.3, 50.0, repeats_small, 2.5, None)
    results += _case(1_000_000, 128, 0.1, 100.0, repeats_large, None, 80.0)
    for slope_deg in (16.0, 20.0):
        results += traverse_worst_case(slope_deg, repeats_large)
    return results
