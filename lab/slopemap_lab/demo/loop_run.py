"""The closed loop (the paper's Test 6, and past it): the map is built while the vehicle drives, a
planner replans on it, and the vehicle follows the newest path to the goal.

Per run, three Zenoh participants: the service (its own ``slopemap serve`` process, as every demo
scene has), the vehicle (publishes poses and clouds from where it is) and the planner
(:mod:`slopemap_lab.demo.planner`, a session of its own that reads only what the service publishes).
Time is simulated, as in the rest of the demo: one step per cloud period, each cloud waits until
the service's Status shows the previous one handled, and the planner replans every
``replan_period_s`` of simulated time on the newest map. The vehicle stands while it has no path.

A run ends when the vehicle is within ``goal_tolerance_m`` of the goal, when the planner has found
no path for ``give_up_s``, or at ``time_limit_s``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import cv2
import numpy as np

from slopemap import render, wire
from slopemap.core.params import LethalParams
from slopemap_lab.demo.planner import PlannerOptions, PlannerParticipant, PlanResult, describe
from slopemap_lab.demo.scene_run import Options, SceneRun
from slopemap_lab.plan.grid import disc
from slopemap_lab.sim.follow import FollowerParams, PathFollower, TrackPoint, track_length_m
from slopemap_lab.sim.lidar import scan, to_frame
from slopemap_lab.sim.scenes import get_scene


@dataclasses.dataclass(frozen=True)
class LoopSpec:
    """One closed-loop run.

    Attributes:
        name: the run's name (its namespace ``demo/<name>`` and picture panel).
        scene: the scene driven.
        title: what the run shows, for the report and the picture.
        planner: how the planner plans.
        sets: ``--set`` items for this run's service (before the user's own).
        time_limit_s: simulated seconds before the run stops, s.
        give_up_s: simulated seconds without a path before the run stops, s.
    """

    name: str
    scene: str
    title: str
    planner: PlannerOptions
    sets: tuple[str, ...] = ()
    time_limit_s: float = 45.0
    give_up_s: float = 3.0


#: The vehicle of the hillside runs: pitch 25 deg, roll 12 deg (``core.traverse``).
HILLSIDE_LIMITS = ("core.traverse.max_pitch_up_deg=25", "core.traverse.max_pitch_down_deg=25",
                   "core.traverse.max_roll_deg=12")
#: The closed-loop runs of each closed-loop scene, in order.
LOOP_RUNS: dict[str, tuple[LoopSpec, ...]] = {
    "test6": (
        LoopSpec("test6-ignored", "test6", "(a) slopes ignored", PlannerOptions("slopes_ignored")),
        LoopSpec("test6-cost", "test6", "(b) the service's cost", PlannerOptions("isotropic")),
    ),
    "hillside": (
        LoopSpec("hillside-lethal16.7", "hillside", "isotropic, lethal 16.7 deg", PlannerOptions("isotropic"),
                 HILLSIDE_LIMITS),
        LoopSpec("hillside-lethal25", "hillside", "isotropic, lethal 25 deg", PlannerOptions("isotropic"),
                 (*HILLSIDE_LIMITS, "core.lethal.lethal_slope_deg=25")),
        LoopSpec("hillside-headings", "hillside", "heading-aware (pitch 25, roll 12)", PlannerOptions("headings"),
                 (*HILLSIDE_LIMITS, "core.lethal.lethal_slope_deg=30")),
    ),
}


@dataclasses.dataclass(frozen=True)
class LoopOptions:
    """What every closed-loop run shares.

    Attributes:
        replan_period_s: simulated time between two replans, s.
        goal_tolerance_m: the goal is reached within this distance, m.
        follower: how the vehicle drives.
        footprint_radius_m: the planner grows what it must avoid by this, m.
    """

    replan_period_s: float = 0.4
    goal_tolerance_m: float = 1.0
    follower: FollowerParams = FollowerParams()
    footprint_radius_m: float = 1.0


class LoopRun(SceneRun):
    """Start a service for one closed-loop run, drive it with the planner in the loop, measure it.

    After :meth:`run`, ``image`` holds the run's picture: its final map with the driven track, the
    start and the goal, over the roll and pitch felt along the track.
    """

    def __init__(self, spec: LoopSpec, opts: Options, progress: Any, label: str,
                 loop: LoopOptions = LoopOptions()) -> None:
        super().__init__(spec.scene, opts, progress, label)
        self.spec = spec
        # The vehicle's top speed is the demo's --speed, as on the paper's scenes.
        self.loop = dataclasses.replace(loop, follower=dataclasses.replace(loop.follower,
                                                                           max_speed_mps=opts.speed_mps))
        self.ns = f"demo/{spec.name}"
        self.log_name = spec.name
        self.run_sets = spec.sets

    def picture_name(self) -> str:
        return f"{self.name}-loop.png"

    def what(self) -> str:
        return f"run {self.spec.name}"

    def _drive_and_score(self, proc: Any, vehicle: Any) -> dict[str, Any]:
        spec, loop = self.spec, self.loop
        cfg = self.loaded.config
        scene = get_scene(spec.scene)
        start_xy, goal_xy = scene.path[0], scene.path[-1]
        keys = cfg.keys.resolved()
        planner_opts = dataclasses.replace(spec.planner, costs=dataclasses.replace(
            spec.planner.costs, nominal_speed_mps=loop.follower.max_speed_mps,
            footprint_radius_m=loop.footprint_radius_m))
        planner = PlannerParticipant(vehicle.endpoint, keys, goal_xy, planner_opts)
        try:
            return self._loop(proc, vehicle, planner, scene, start_xy, goal_xy)
        finally:
            planner.close()

    def _loop(self, proc: Any, vehicle: Any, planner: PlannerParticipant, scene: Any,
              start_xy: tuple[float, float], goal_xy: tuple[float, float]) -> dict[str, Any]:
        spec, loop, opts = self.spec, self.loop, self.opts
        cfg = self.loaded.config
        map_frame, vehicle_frame = cfg.input.map_frame, cfg.input.vehicle_frame
        start_ns = time.time_ns() // 1_000_000 * 1_000_000
        yaw0 = math.atan2(goal_xy[1] - start_xy[1], goal_xy[0] - start_xy[0])
        follower = PathFollower(scene, start_xy, yaw0, loop.follower, start_ns=start_ns)
        pose_dt = 1.0 / opts.pose_rate_hz
        substeps = max(1, int(round(opts.pose_rate_hz / opts.rate_hz)))
        limit_s = spec.time_limit_s if opts.seconds is None else min(spec.time_limit_s, opts.seconds)
        total = int(math.ceil(limit_s * opts.rate_hz))
        rng = np.random.default_rng(opts.seed)
        sent = poses_sent = 0
        replans: list[PlanResult] = []
        first_path: np.ndarray | None = None
        next_replan_s = 0.0
        no_path_since: float | None = None
        reached_s: float | None = None
        end_reason = "time limit"
        refused_moves = 0
        guard = None if spec.planner.mode == "slopes_ignored" else (lambda x, y: not planner.known_lethal(x, y))

        def guarded(x: float, y: float) -> bool:
            nonlocal refused_moves
            ok = guard is None or guard(x, y)
            refused_moves += not ok
            return ok

        vehicle.put_pose(follower.pose(), map_frame)
        poses_sent += 1
        self.progress.start(self.label, float(limit_s), "s simulated")
        try:
            for k in range(total):
                t_s = follower.t_s
                if t_s + 1e-9 >= next_replan_s:
                    result = planner.replan(follower.x, follower.y, follower.yaw)
                    replans.append(result)
                    next_replan_s = t_s + loop.replan_period_s
                    if result.status == "ok":
                        follower.set_path(result.path_xy, result.speed_caps_mps)
                        first_path = result.path_xy if first_path is None else first_path
                        no_path_since = None
                    else:
                        follower.stop()
                        if result.status == "no_path" and no_path_since is None:
                            no_path_since = t_s
                if no_path_since is not None and t_s - no_path_since >= spec.give_up_s:
                    end_reason = f"no path for {spec.give_up_s:g} s ({replans[-1].reason})"
                    break
                pose_at_cloud = follower.pose()
                for _ in range(substeps):
                    follower.step(pose_dt, guarded)
                    vehicle.put_pose(follower.pose(), map_frame)
                    poses_sent += 1
                cloud = scan(scene, pose_at_cloud, opts.lidar, rng)  # overlaps the service's work on the last
                self._handled(proc, vehicle, sent, poses_sent)
                payload = vehicle.encode_cloud(to_frame(cloud.xyz, pose_at_cloud).astype(np.float32),
                                               cloud.roughness, pose_at_cloud.stamp_ns, vehicle_frame)
                vehicle.put_cloud(payload)
                sent += 1
                self.progress.update(follower.t_s)
                if math.hypot(follower.x - goal_xy[0], follower.y - goal_xy[1]) <= loop.goal_tolerance_m:
                    reached_s = follower.t_s
                    end_reason = "reached the goal"
                    break
            status = self._handled(proc, vehicle, sent, poses_sent)
        except BaseException:
            self.progress.abort()
            raise
        gridmap = self._fetch_map(vehicle, status)
        result = self._measure(scene, follower.track, replans, goal_xy, reached_s, end_reason, status)
        result.update({"frames": sent, "poses": poses_sent, "refused_moves": refused_moves,
                       "planner": describe(planner.options), "costmaps_received": planner.costmaps_received})
        self.progress.finish(f"{end_reason}; {sent} clouds, {len(replans)} replans", done=follower.t_s)
        self._render_run(gridmap, follower.track, start_xy, goal_xy, result)
        return result

    def _measure(self, scene: Any, track: list[TrackPoint], replans: list[PlanResult], goal_xy: tuple[float, float],
                 reached_s: float | None, end_reason: str, status: Any) -> dict[str, Any]:
        r = self.loaded.config.core.grid.resolution_m
        xy = np.array([(p.x_m, p.y_m) for p in track])
        lo = np.floor(xy.min(axis=0) / r).astype(int) - 30
        hi = np.ceil(xy.max(axis=0) / r).astype(int) + 30
        shape = (int(hi[1] - lo[1]), int(hi[0] - lo[0]))
        lethal_deg = self.loaded.config.core.lethal.lethal_slope_deg
        # lethal truth is the paper's threshold (the service's default) in every run, whatever the run's own
        truth = scene.truth(int(lo[0]), int(lo[1]), shape, r, LethalParams().lethal_slope_deg)
        cells = np.floor(xy / r).astype(int) - lo
        rows, cols = cells[:, 1], cells[:, 0]
        entered = {(int(a), int(b)) for a, b in zip(rows, cols) if truth["lethal"][a, b]}
        under = np.degrees(truth["slope"])
        # the max true slope under the footprint: a grey dilation by its disc
        under_fp = cv2.dilate(under.astype(np.float32), disc(self.loop.footprint_radius_m / r))
        roll = np.degrees([abs(p.roll_rad) for p in track])
        pitch = np.degrees([abs(p.pitch_rad) for p in track])
        ok = [p for p in replans if p.status == "ok"]
        sim_s = track[-1].t_s
        return {
            "run": self.spec.name, "scene": self.spec.scene, "title": self.spec.title, "mode": self.spec.planner.mode,
            "service_lethal_slope_deg": lethal_deg,
            "reached": reached_s is not None, "time_to_goal_s": reached_s, "end": end_reason, "sim_s": sim_s,
            "path_length_m": track_length_m(track),
            "lethal_truth_cells_entered": len(entered), "lethal_truth_m2_entered": len(entered) * r * r,
            "max_true_slope_under_footprint_deg": float(under_fp[rows, cols].max()),
            "max_roll_deg": float(roll.max()), "max_pitch_deg": float(pitch.max()),
            "max_height_m": float(max(p.z_m for p in track)),
            "replans": len(replans), "replans_ok": len(ok), "replan_rate_hz": len(replans) / max(sim_s, 1e-9),
            "no_path_replans": sum(p.status == "no_path" for p in replans),
            "planning_ms_p50": float(np.median([p.planning_s for p in replans]) * 1e3) if replans else None,
            "planning_ms_max": float(max(p.planning_s for p in replans) * 1e3) if replans else None,
            "update_ms_p50": status.update_ms.p50, "update_ms_p95": status.update_ms.p95,
            "track": [[round(p.t_s, 3), round(p.x_m, 3), round(p.y_m, 3), round(math.degrees(p.roll_rad), 2),
                       round(math.degrees(p.pitch_rad), 2)] for p in track[::5]],
        }

    def _render_run(self, gridmap: Any, track: list[TrackPoint], start_xy: tuple[float, float],
                    goal_xy: tuple[float, float], result: dict[str, Any]) -> None:
        layers = dict(wire.grid_map_arrays(gridmap))
        lp = self.loaded.config.core.lethal
        xy = np.array([(p.x_m, p.y_m) for p in track])
        m = result
        figures = (f"{m['path_length_m']:.1f} m, " + (f"goal in {m['time_to_goal_s']:.1f} s" if m["reached"]
                                                       else m["end"]))
        marks = render.PathMarks(xy, start_xy, goal_xy, vehicle_yaw_rad=track[-1].yaw_rad)
        panel = render.render_path_panel(layers, (gridmap.origin.x, gridmap.origin.y), gridmap.resolution, marks,
                                         title=f"{self.spec.title}: {figures}", lethal_slope_deg=lp.lethal_slope_deg,
                                         scale=self.opts.scale)
        d = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
        roll_limit = self.loaded.config.core.traverse.max_roll_deg
        # Nose up plotted positive (ROS pitch is negative nose up): a climb reads as a rise.
        plot = render.attitude_plot(d, np.degrees([p.roll_rad for p in track]),
                                    -np.degrees([p.pitch_rad for p in track]), width=panel.shape[1],
                                    roll_limit_deg=roll_limit, span_deg=40.0)
        self.image = np.vstack([panel, plot])
        if self.spec.planner.mode == "headings" and "headings_blocked" in layers:  # what the planner read
            roses = render.render_heading_roses(
                layers, self.loaded.config.core.traverse.heading_bins,
                render.Decor(scale=self.opts.scale + 1, title=self.spec.name, legend=True),
                lethal_slope_deg=lp.lethal_slope_deg, every_cells=6)
            path = self.opts.out / f"{self.spec.name}-roses.png"
            render.write_png(str(path), roses)
            result["roses_png"] = str(path)
