"""The raw-cloud scenes: whole LiDAR scans, objects and all, that the service segments itself.

The service's one cloud source is ``kind = "raw"`` in the sensor's frame, with the obstacle layer
folded into its cost (``core.obstacles``). The vehicle publishes each scan in the sensor frame;
an in-process twin maps the same drive from the truth-labelled ground points alone (what a
perfect segmentation would hand over). The report compares the two maps (slope RMSE over the
cells both know, lethal IoU off the objects' footprints), measures both against the terrain away
from objects, and says what became of the objects' cells in the service's map: obstacle, lethal
as a slope, or free.

The forest scenes (:data:`SETUPS`) drive a small tracked robot under trees: its 128-beam sensor
0.7 m up, level (``forest``) or pitched 19 deg down with each sweep taken while driving and sent
as its driver sends it, organized with (0, 0, 0) no-returns and per-point times
(``forest_tilted``). They are scored against the terrain where the LiDAR saw ground: how many of
those cells the map knows, how far its slopes are off, and for the tilted mount how far its slopes
are from the level one's.
"""

from __future__ import annotations

import dataclasses
import json
import time
from typing import Any

import cv2
import numpy as np

from slopemap import render, wire
from slopemap.core import layers
from slopemap.core.mapper import SlopeMapper
from slopemap_lab.demo.participants import DemoError
from slopemap_lab.demo.scene_run import Options, SceneRun, frame_count
from slopemap_lab.sim import metrics
from slopemap_lab.sim.drive import Drive
from slopemap_lab.sim.drivers import encode_driver_cloud_cdr
from slopemap_lab.sim.lidar import LidarOptions
from slopemap_lab.sim.objects import get_object_scene, truth_labels
from slopemap_lab.sim.organized import organize

#: The sensor's frame_id on the wire.
SENSOR_FRAME = "lidar"
#: Where the service found obstacles, drawn over its map (orange), BGR.
OBSTACLE_BGR = (0, 140, 255)
#: The scans' topic in a ``demo --bag`` of a raw scene.
BAG_TOPIC = "/lidar/points"
#: The forest scenes are scored on the cells whose ground the LiDAR saw within this range, m.
SEEN_RANGE_M = 20.0


@dataclasses.dataclass(frozen=True)
class RawSetup:
    """How a raw-cloud scene is driven, when not as the demo's own options say.

    Attributes:
        scene: the scene with objects it drives.
        lidar: its sensor (None: the demo's).
        sets: configuration the vehicle's kind needs (``--set`` items).
        driver: send each scan as this driver lays it out (:data:`slopemap_lab.sim.drivers.LAYOUTS`),
            as ROS 2 CDR; None: msgpack of the returns.
        level: the scene whose level mount this one's slopes are compared with.
        seconds: the drive's length unless ``--seconds`` says otherwise, s.
    """

    scene: str
    lidar: LidarOptions | None = None
    sets: tuple[str, ...] = ()
    driver: str | None = None
    level: str | None = None
    seconds: float | None = None


#: A tracked robot's Ouster: 128 beams over 45 deg, 0.7 m up; half the columns keep the demo short.
_ROBOT_LIDAR = LidarOptions(rings=128, fov_min_deg=-22.5, fov_max_deg=22.5, azimuth_step_deg=360 / 512,
                            mount_height_m=0.7, max_range_m=60.0)
#: ... a robot 1 m tall with a small body: nearer returns than 1 m are itself, above 1.5 m is overhead.
_ROBOT_SETS = ("input.ground_segmentation.min_range_m=1.0", "input.ground_segmentation.obstacle_max_m=1.5")
SETUPS: dict[str, RawSetup] = {
    "street_objects": RawSetup("street_objects"),
    "forest": RawSetup("forest", _ROBOT_LIDAR, _ROBOT_SETS, seconds=4.0),
    "forest_tilted": RawSetup("forest", dataclasses.replace(_ROBOT_LIDAR, mount_pitch_deg=19.0, sweep_s=0.1),
                              _ROBOT_SETS, driver="ouster", level="forest", seconds=4.0),
}


class RawRun(SceneRun):
    """Start a service that segments raw clouds, drive a scene with objects, compare its map."""

    def __init__(self, name: str, opts: Options, progress: Any, label: str) -> None:
        self.setup = SETUPS.get(name, RawSetup(name))
        if self.setup.lidar is not None:
            opts = dataclasses.replace(opts, lidar=self.setup.lidar)
        if self.setup.seconds is not None and opts.seconds is None:
            opts = dataclasses.replace(opts, seconds=self.setup.seconds)
        super().__init__(name, opts, progress, label)
        # The sensor's mounting as the simulation casts from it (height, and pitch and roll if tilted).
        source = {"key": "{ns}/lidar", "name": "lidar", "frame": SENSOR_FRAME, "kind": "raw",
                  "extrinsic": opts.lidar.extrinsic_config()}
        self.run_sets = (f"input.clouds=[{json.dumps(source)}]", "core.obstacles.enabled=true",
                         "core.obstacles.in_cost=true", *self.setup.sets)

    def _drive_and_score(self, proc: Any, vehicle: Any) -> dict[str, Any]:
        opts, cfg = self.opts, self.loaded.config
        scene = get_object_scene(self.setup.scene)
        start_ns = time.time_ns() // 1_000_000 * 1_000_000
        drive = Drive(scene, speed_mps=opts.speed_mps, lidar=opts.lidar, lidar_rate_hz=opts.rate_hz,
                      seed=opts.seed, start_ns=start_ns)
        seconds = drive.duration_s if opts.seconds is None else min(opts.seconds, drive.duration_s)
        twin = SlopeMapper(cfg.core)  # the truth-labelled ground, obstacles off: the reference
        twin_snap = None
        lidar_key = f"{self.ns}/lidar"
        driver = self.setup.driver
        pub = vehicle.session.declare_publisher(lidar_key, encoding=wire.ENCODING_CDR if driver else
                                                wire.ENCODING_MSGPACK)
        seen: set[int] = set()  # cells (global index) where the LiDAR saw ground within SEEN_RANGE_M
        period = int(round(1e9 / opts.pose_rate_hz))
        next_pose = start_ns
        sent = poses = 0
        self.progress.start(self.label, frame_count(seconds, opts.rate_hz))
        try:
            for stamp, s in drive.scans(seconds):
                labels = truth_labels(scene, s.xyz, s.kind)
                # The sweep's poses too: a scan taken while driving is placed by its points' times.
                while next_pose <= stamp + period + int(opts.lidar.sweep_s * 1e9):
                    vehicle.put_pose(drive.reported_pose(next_pose), cfg.input.map_frame)
                    next_pose += period
                    poses += 1
                self._handled(proc, vehicle, sent, poses)
                if driver is not None:
                    cloud = organize(s, opts.lidar, stamp, labels, no_return="zero")
                    pub.put(encode_driver_cloud_cdr(cloud, driver, SENSOR_FRAME))
                else:  # the sensor frame at each point's firing instant, as a driver sends it
                    pub.put(wire.encode_cloud_msgpack(s.xyz_sensor, s.roughness, stamp, SENSOR_FRAME))
                sent += 1
                g = labels
                near = np.hypot(*(s.xyz[:, :2] - np.asarray(s.origin[:2])).T) <= SEEN_RANGE_M
                seen.update(_cell_ids(s.xyz[g & near], cfg.core.grid.resolution_m).tolist())
                reported = drive.reported_pose(stamp)
                self._vehicle_xy = reported.position[:2]
                twin_snap = twin.update(s.xyz[g], s.roughness[g], reported)
                self.progress.update(sent)
            status = self._handled(proc, vehicle, sent, poses)
        except BaseException:
            self.progress.abort()
            raise
        finally:
            pub.undeclare()
        gridmap = self._fetch_map(vehicle, status)
        result = self._compare(scene, gridmap, twin_snap, status)
        result.update({"frames": sent, "poses": poses, "drive_s": seconds})
        if self.setup.scene == "forest":
            result.update(self._seen_ground(scene, gridmap, seen))
        self.progress.finish(f"slope RMSE vs truth-labelled {result['raw_vs_labels_slope_rmse_deg']:.2f} deg, "
                             f"{result['object_cells_obstacle']} object cells obstacles")
        return result

    def _seen_ground(self, scene: Any, gridmap: Any, seen: set[int]) -> dict[str, Any]:
        """The forest's scores: of the cells within SEEN_RANGE_M of the vehicle whose ground the
        LiDAR saw (off the trunks and bushes), the share the map knows and its slope error there;
        with a level run to compare with, the median slope difference. Saves its slopes for a
        tilted run to compare with."""
        got = dict(wire.grid_map_arrays(gridmap))
        r = gridmap.resolution
        ix0, iy0 = int(round(gridmap.origin.x / r)), int(round(gridmap.origin.y / r))
        rows, cols = gridmap.shape
        ix, iy = np.meshgrid(ix0 + np.arange(cols), iy0 + np.arange(rows))
        ids = _cell_ids(np.column_stack([(ix.ravel() + 0.5) * r, (iy.ravel() + 0.5) * r]), r).reshape(rows, cols)
        vx, vy = self._vehicle_xy
        within = np.hypot((ix + 0.5) * r - vx, (iy + 0.5) * r - vy) <= SEEN_RANGE_M
        foot = scene.object_footprint(ix0, iy0, (rows, cols), r)
        ref = np.isin(ids, np.fromiter(seen, np.int64, len(seen))) & within & ~foot
        slope = got[layers.SLOPE]
        known = np.isfinite(slope) & ref
        terrain = scene.truth(ix0, iy0, (rows, cols), r)[layers.SLOPE]
        err = np.degrees(np.abs(slope[known] - terrain[known]))
        out: dict[str, Any] = {
            "ground_seen_cells": int(ref.sum()),
            "ground_seen_known_fraction": float(known.sum() / max(1, ref.sum())),
            "terrain_slope_median_err_deg": float(np.median(err)) if err.size else None,
        }
        np.savez_compressed(self.opts.out / f"{self.name}-slope.npz", slope=slope, origin=np.array([ix0, iy0]))
        level = self.opts.out / f"{self.setup.level}-slope.npz" if self.setup.level else None
        if level is not None and level.exists():
            with np.load(level) as other:
                same_window = tuple(other["origin"]) == (ix0, iy0) and other["slope"].shape == slope.shape
                if same_window:
                    both = np.isfinite(slope) & np.isfinite(other["slope"]) & within
                    out["vs_level_median_deg"] = float(np.median(np.degrees(np.abs(slope[both] - other["slope"][both]))))
        return out

    def _compare(self, scene: Any, gridmap: Any, twin_snap: Any, status: Any) -> dict[str, Any]:
        got = dict(wire.grid_map_arrays(gridmap))
        r = gridmap.resolution
        ix0, iy0 = int(round(gridmap.origin.x / r)), int(round(gridmap.origin.y / r))
        if (twin_snap.origin_ix, twin_snap.origin_iy, twin_snap.shape) != (ix0, iy0, tuple(gridmap.shape)):
            raise DemoError(f"scene {self.name}: the service's window and the twin's differ")
        ref = twin_snap.layers
        foot = scene.object_footprint(ix0, iy0, tuple(gridmap.shape), r)
        a, b = got[layers.SLOPE], ref[layers.SLOPE]
        both = np.isfinite(a) & np.isfinite(b)
        near = cv2.dilate(foot.astype(np.uint8), np.ones((11, 11), np.uint8)).astype(bool)  # 1.5 m at 0.3 m
        terrain = scene.truth(ix0, iy0, tuple(gridmap.shape), r)[layers.SLOPE]
        la = got[layers.LETHAL] == 1
        obstacle = got.get(layers.OBSTACLE, np.zeros(a.shape, np.uint8)) == 1
        cost = got[layers.COST]
        seen = foot & (cost != layers.UNKNOWN_COST)
        out = {
            "raw_vs_labels_slope_rmse_deg": metrics.slope_rmse_deg(a, b, both),
            "raw_vs_labels_slope_rmse_far_deg": metrics.slope_rmse_deg(a, b, both & ~near),
            # Off the objects' footprints, where the reference has no obstacles to show.
            "raw_vs_labels_lethal_iou": metrics.lethal_scores(got[layers.LETHAL], ref[layers.LETHAL],
                                                              both & ~foot)["iou"],
            # Both maps against the terrain itself where both know it, away from objects.
            "terrain_slope_rmse_deg_raw": metrics.slope_rmse_deg(a, terrain, both & ~near),
            "terrain_slope_rmse_deg_labels": metrics.slope_rmse_deg(b, terrain, both & ~near),
            "object_cells_seen": int(seen.sum()), "object_cells_obstacle": int((seen & obstacle).sum()),
            "object_cells_lethal_slope": int((seen & la & ~obstacle).sum()),
            "object_cells_free": int((seen & (cost == layers.COST_FREE)).sum()),
            "update_ms_p50": status.update_ms.p50, "update_ms_p95": status.update_ms.p95,
            "clouds_processed": status.counters.get("clouds_processed", 0),
        }
        self._render(gridmap, got, ref, obstacle, out)
        return out

    def _render(self, gridmap: Any, got: dict, ref: Any, obstacle: np.ndarray, out: dict[str, Any]) -> None:
        lp = self.loaded.config.core.lethal
        scale = self.opts.scale
        r = gridmap.resolution
        left = render.render_map(got, render.Decor(scale=scale, legend=True, resolution_m=r,
                                                   title=f"{self.name}: raw clouds, segmented (orange: obstacles)",
                                                   key_extra=(("obstacle", OBSTACLE_BGR),)),
                                 lethal_slope_deg=lp.lethal_slope_deg)
        rows, cols = obstacle.shape
        drawn = cv2.resize(np.flipud(obstacle).astype(np.uint8), (cols * scale, rows * scale),
                           interpolation=cv2.INTER_NEAREST).astype(bool)  # north up, as the map
        left[22:22 + rows * scale][drawn] = OBSTACLE_BGR  # below the 22 px title strip
        right = render.render_map(dict(ref), render.Decor(scale=scale, legend=True, resolution_m=r,
                                                          title="the same drive, truth-labelled ground (in-process)"),
                                  lethal_slope_deg=lp.lethal_slope_deg)
        path = self.opts.out / f"{self.name}.png"
        render.write_png(str(path), render.hstack_panels([left, right]))
        out["png"] = str(path)


def _cell_ids(xy: np.ndarray, resolution_m: float) -> np.ndarray:
    """One int64 per map cell of each point of ``xy`` (float ``(N, >=2)``, m): ``ix * 2^32 + iy``."""
    ij = np.floor(np.asarray(xy[:, :2], np.float64) / resolution_m).astype(np.int64)
    return (ij[:, 0] << 32) + (ij[:, 1] & 0xFFFFFFFF)


def bag_config_toml(name: str) -> str:
    """The configuration that maps ``demo --bag`` of the raw scene ``name`` as the demo's service
    does: the scan topic as a raw source with the sensor's extrinsic, obstacles on, the vehicle's
    own settings."""
    setup = SETUPS[name]
    lidar = setup.lidar or LidarOptions()
    ext = lidar.extrinsic_config()
    lines = [f"# slopemap demo --scenes {name} --bag: the configuration that maps the bag", "",
             "[[input.clouds]]", 'key = "{ns}/lidar"', 'name = "lidar"', 'kind = "raw"',
             f'topic = "{BAG_TOPIC}"',
             f"extrinsic = {{ translation = {list(ext['translation'])}, rotation = {list(ext['rotation'])} }}", ""]
    tables: dict[str, list[str]] = {"core.obstacles": ["enabled = true", "in_cost = true"]}
    for item in setup.sets:
        key, value = item.split("=", 1)
        table, leaf = key.rsplit(".", 1)
        tables.setdefault(table, []).append(f"{leaf} = {value}")
    for table, rows in tables.items():
        lines += [f"[{table}]", *rows, ""]
    return "\n".join(lines)
