"""Accuracy of the method and of each departure from the paper, against analytic planes.

A 64-ring LiDAR on a 2 m mount drives slowly over planes of known slope and azimuth; 2 cm of
height noise is added to every return. The same scans go through every configuration, so the
differences are the method's alone. Not a timing benchmark: ``median_ms`` is left empty and the
figures are in ``extra``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from slopemap_lab.bench.common import Result
from slopemap.core import layers
from slopemap.core.mapper import SlopeMapper
from slopemap.core.params import CoreParams
from slopemap.core.pose import Pose
from slopemap_lab.sim.lidar import LidarOptions, scan
from slopemap_lab.sim.scenes import plane

LIDAR = LidarOptions(rings=64, azimuth_step_deg=0.4, range_noise_m=0.0, max_range_m=40.0)
HEIGHT_NOISE_M = 0.02
RADIUS_M = 20.0

CONFIGS = {
    "paper": {"slope_fusion": "paper", "gradient_full_support": False},
    "paper+full_support": {"slope_fusion": "paper", "gradient_full_support": True},
    "vector": {"slope_fusion": "vector", "gradient_full_support": False},
    "vector+full_support (default)": {"slope_fusion": "vector", "gradient_full_support": True},
}


def _params(slope_fusion: str, gradient_full_support: bool) -> CoreParams:
    p = CoreParams()
    return dataclasses.replace(
        p, fusion=dataclasses.replace(p.fusion, slope_fusion=slope_fusion),
        instant=dataclasses.replace(p.instant, gradient_full_support=gradient_full_support))


def _scans(slope_deg: float, azimuth_deg: float, n: int, seed: int):
    scene = plane(slope_deg, azimuth_deg)
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        x = 0.25 * i
        pose = Pose(i * 100_000_000, (x, 0.0, float(scene.ground(np.array(x), np.array(0.0)))))
        xyz = scan(scene, pose, LIDAR, rng).xyz.copy()
        xyz[:, 2] += rng.normal(0.0, HEIGHT_NOISE_M, len(xyz)).astype(np.float32)
        out.append((xyz, pose))
    return out


def _score(snap, slope_deg: float, azimuth_deg: float) -> tuple[float, float, float]:
    xc, yc = snap.cell_centres()
    vx, vy = snap.vehicle.position[:2]
    slope = snap.layers[layers.SLOPE]
    near = np.hypot(xc - vx, yc - vy) <= RADIUS_M
    known = near & np.isfinite(slope)
    rmse = math.sqrt(np.mean((np.degrees(slope[known]) - slope_deg) ** 2))
    err = np.angle(np.exp(1j * (snap.layers[layers.SLOPE_DIR][known] - math.radians(azimuth_deg))))
    dir_rms = math.degrees(math.sqrt(np.mean(err**2))) if slope_deg >= 5.0 else float("nan")
    return rmse, dir_rms, known.sum() / near.sum()


def run(*, quick: bool = False) -> list[Result]:
    planes = [(0.0, 0.0), (10.0, 135.0), (20.0, 180.0), (30.0, -45.0)]
    n_scans = 8 if quick else 20
    results = []
    for slope_deg, azimuth_deg in planes:
        scans = _scans(slope_deg, azimuth_deg, n_scans, seed=int(slope_deg))
        for name, cfg in CONFIGS.items():
            mapper = SlopeMapper(_params(**cfg))
            for xyz, pose in scans:
                snap = mapper.update(xyz, None, pose)
            rmse, dir_rms, cov = _score(snap, slope_deg, azimuth_deg)
            results.append(Result(
                f"accuracy.plane({slope_deg:g} deg)[{name}]",
                target="slope RMSE <= 0.5 deg, direction <= 2 deg",
                extra={"slope_rmse_deg": round(rmse, 3),
                       "dir_rms_deg": "-" if math.isnan(dir_rms) else round(dir_rms, 2),
                       "coverage": round(float(cov), 3), "scans": n_scans}))
    return results
