"""Drive a scene in-process through the mapper and score the final map against the truth."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

from slopemap.core.mapper import SlopeMapper
from slopemap.core.params import CoreParams
from slopemap.core.snapshot import MapSnapshot
from slopemap_lab.sim import metrics
from slopemap_lab.sim.drive import Drive
from slopemap_lab.sim.scenes import Scene, get_scene


def truth_for(snapshot: MapSnapshot, scene: Scene, lethal_slope_deg: float) -> dict:
    """The scene's truth on ``snapshot``'s lattice."""
    return scene.truth(snapshot.origin_ix, snapshot.origin_iy, snapshot.shape, snapshot.resolution_m,
                       lethal_slope_deg)


def score(snapshot: MapSnapshot, scene: Scene, params: CoreParams, *, radius_m: float = 20.0) -> dict:
    """:func:`slopemap_lab.sim.metrics.evaluate` of ``snapshot`` around its vehicle."""
    lp = params.lethal
    truth = truth_for(snapshot, scene, lp.lethal_slope_deg)
    x, y, _ = snapshot.vehicle.position
    disc = metrics.Disc(snapshot.resolution_m, snapshot.origin_m, (x, y), radius_m)
    return metrics.evaluate(dict(snapshot.layers), truth, disc, lethal_slope_deg=lp.lethal_slope_deg,
                            kernel_cells=lp.kernel_cells(snapshot.resolution_m))


def run_scene(scene: str | Scene | Drive, params: CoreParams = CoreParams(), *, seconds: float | None = None,
              radius_m: float = 20.0, compare_filter: bool = True,
              on_frame: Callable[[MapSnapshot], None] | None = None) -> tuple[MapSnapshot, dict]:
    """Drive a scene for ``seconds`` (default: the whole path) and return the final snapshot and
    its metrics.

    ``scene`` is a :class:`Drive` (the scene and the vehicle: speed, LiDAR, its rate, pose noise,
    seed), or a :class:`Scene` or its name, driven by the default ``Drive(scene)``. The mapper
    gets map-frame clouds with roughness and the reported pose. With ``compare_filter`` the same
    clouds also go through a second mapper with the vegetation filter off, adding
    ``false_lethal_veg_off_m2`` (its false-lethal area under vegetation),
    ``veg_filter_removed_fraction`` (``1 - on / off``) and ``lethal_iou_filter_off``.
    """
    if isinstance(scene, Drive):
        vehicle = scene
    else:
        vehicle = Drive(get_scene(scene) if isinstance(scene, str) else scene)
    scene = vehicle.scene
    mapper = SlopeMapper(params)
    off_params = dataclasses.replace(params, lethal=dataclasses.replace(params.lethal,
                                                                        vegetation_filter=False))
    off = SlopeMapper(off_params) if compare_filter and params.lethal.vegetation_filter else None
    snap = snap_off = None
    frames = 0
    for frame in vehicle.frames(seconds):
        snap = mapper.update(frame.xyz, frame.roughness, frame.pose)
        if off is not None:
            snap_off = off.update(frame.xyz, frame.roughness, frame.pose)
        if on_frame is not None:
            on_frame(snap)
        frames += 1
    if snap is None:
        raise ValueError("the drive produced no frames (seconds too small?)")
    result = score(snap, scene, params, radius_m=radius_m)
    if snap_off is not None:
        m_off = score(snap_off, scene, off_params, radius_m=radius_m)
        result["false_lethal_veg_off_m2"] = m_off["false_lethal_veg_m2"]
        on, offa = result["false_lethal_veg_m2"], m_off["false_lethal_veg_m2"]
        result["veg_filter_removed_fraction"] = 1.0 - on / offa if offa else float("nan")
        result["lethal_iou_filter_off"] = m_off["lethal_iou"]
    result["frames"] = frames
    return snap, result
