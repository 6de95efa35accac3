"""The raw-cloud scene: whole LiDAR scans, objects and all, that the service segments itself.

The service's one cloud source is ``kind = "raw"`` in the sensor's frame, with the obstacle layer
folded into its cost (``core.obstacles``). The vehicle publishes each scan in the sensor frame;
an in-process twin maps the same drive from the truth-labelled ground points alone (what a
perfect segmentation would hand over). The report compares the two maps (slope RMSE over the
cells both know, lethal IoU off the objects' footprints), measures both against the terrain away
from objects, and says what became of the objects' cells in the service's map: obstacle, lethal
as a slope, or free.
"""

from __future__ import annotations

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
from slopemap_lab.sim.objects import get_object_scene, raw_frames

#: The sensor's frame_id on the wire.
SENSOR_FRAME = "lidar"
#: Where the service found obstacles, drawn over its map (orange), BGR.
OBSTACLE_BGR = (0, 140, 255)


class RawRun(SceneRun):
    """Start a service that segments raw clouds, drive a scene with objects, compare its map."""

    def __init__(self, name: str, opts: Options, progress: Any, label: str) -> None:
        super().__init__(name, opts, progress, label)
        # The sensor's mounting as the simulation casts from it (height, and pitch and roll if tilted).
        source = {"key": "{ns}/lidar", "name": "lidar", "frame": SENSOR_FRAME, "kind": "raw",
                  "extrinsic": opts.lidar.extrinsic_config()}
        self.run_sets = (f"input.clouds=[{json.dumps(source)}]", "core.obstacles.enabled=true",
                         "core.obstacles.in_cost=true")

    def _drive_and_score(self, proc: Any, vehicle: Any) -> dict[str, Any]:
        opts, cfg = self.opts, self.loaded.config
        scene = get_object_scene(self.name)
        start_ns = time.time_ns() // 1_000_000 * 1_000_000
        drive = Drive(scene, speed_mps=opts.speed_mps, lidar=opts.lidar, lidar_rate_hz=opts.rate_hz,
                      seed=opts.seed, start_ns=start_ns)
        seconds = drive.duration_s if opts.seconds is None else min(opts.seconds, drive.duration_s)
        twin = SlopeMapper(cfg.core)  # the truth-labelled ground, obstacles off: the reference
        twin_snap = None
        lidar_key = f"{self.ns}/lidar"
        pub = vehicle.session.declare_publisher(lidar_key, encoding=wire.ENCODING_MSGPACK)
        period = int(round(1e9 / opts.pose_rate_hz))
        next_pose = start_ns
        sent = poses = 0
        self.progress.start(self.label, frame_count(seconds, opts.rate_hz))
        try:
            for frame in raw_frames(drive, seconds):
                while next_pose <= frame.stamp_ns + period:
                    vehicle.put_pose(drive.reported_pose(next_pose), cfg.input.map_frame)
                    next_pose += period
                    poses += 1
                self._handled(proc, vehicle, sent, poses)
                local = frame.xyz_sensor  # the sensor frame at each point's firing instant, as a driver sends it
                pub.put(wire.encode_cloud_msgpack(local, frame.roughness, frame.stamp_ns, SENSOR_FRAME))
                sent += 1
                g = frame.is_ground
                twin_snap = twin.update(frame.xyz[g], frame.roughness[g], frame.pose)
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
        self.progress.finish(f"slope RMSE vs truth-labelled {result['raw_vs_labels_slope_rmse_deg']:.2f} deg, "
                             f"{result['object_cells_obstacle']} object cells obstacles")
        return result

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
