"""One demo scene, end to end: a service of its own, the simulated vehicle driving it, the map scored.

Per scene, two Zenoh participants (:mod:`slopemap_lab.demo.participants`):

- the service, ``python -m slopemap serve`` in its own process, peer mode, listening on
  ``tcp/127.0.0.1:<free port>`` with multicast scouting off, keys under ``demo/<scene>``;
- the simulated vehicle, a peer session in this process that connects to that endpoint. It
  ray-casts a LiDAR over the scene while driving its path, publishes poses and ground clouds
  (with roughness, in the vehicle frame, so the service places them with the pose it
  interpolates at the cloud's stamp), then ``get``s the map from ``demo/<scene>/slope_map/latest``
  and scores it against the scene's truth.

One service per scene (rather than one service reset between scenes) keeps each scene's map,
counters and update times its own, with nothing to reset and no stale map to read by mistake.

The vehicle waits, before each cloud, until the service's Status shows the previous one handled,
so no cloud is dropped for overload and the service maps exactly the clouds the in-process
twin (a :class:`SlopeMapper` with ``vegetation_filter = false``, fed the same decoded clouds and
poses) maps; the twin gives the "without the filter" figures (a second twin, the same with the
paper's vegetation rule, gives the paper's), and since the filter does not touch
the slope layer, its slope layer must equal the service's, which the report checks.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from slopemap import render, wire
from slopemap.config import ConfigError, KeysSection, Loaded, load, parse_set
from slopemap.core.mapper import SlopeMapper
from slopemap.core.pose import quaternion_yaw, transform_points
from slopemap_lab.demo.participants import DemoError, Vehicle, serve_flags
from slopemap_lab.process import ServiceProcess
from slopemap.service.session import free_loopback_port, loopback_endpoint
from slopemap_lab.sim import metrics
from slopemap_lab.sim.drive import Drive
from slopemap_lab.sim.lidar import LidarOptions, to_frame
from slopemap_lab.sim.run import score
from slopemap_lab.sim.scenes import SCENES, get_scene

#: The paper's section 4 scenes, in its order.
DEMO_SCENES = ("street", "slopes", "berms", "cluttered", "ridge", "vegetation")
#: The closed-loop scenes (:mod:`slopemap_lab.demo.loop_run`): a planner drives on the live map.
LOOP_SCENES = ("test6", "hillside")
#: The raw-cloud scenes (:mod:`slopemap_lab.demo.raw_run`): whole scans, objects and all.
RAW_SCENES = ("street_objects", "forest", "forest_tilted")
#: How often the service publishes Status during the demo: the vehicle paces itself on it.
STATUS_PERIOD_S = 0.05


def parse_scenes(text: str) -> list[str]:
    """Scene names from ``a,b`` (``all`` = the paper's scenes, then the closed loops); ValueError naming
    a bad one."""
    names = [n.strip() for n in text.split(",") if n.strip()]
    if names == ["all"]:
        return [*DEMO_SCENES, *RAW_SCENES, *LOOP_SCENES]
    if not names:
        raise ValueError("--scenes is empty")
    for n in names:
        if (n not in SCENES and n not in RAW_SCENES) or n == "plane":
            raise ValueError(f"unknown scene {n!r}; choose from {', '.join((*DEMO_SCENES, *RAW_SCENES, *LOOP_SCENES))}")
    return list(dict.fromkeys(names))


def check_user_sets(items: list[str]) -> None:
    """The demo owns the zenoh and keys sections (loopback endpoints, a namespace per scene)."""
    for item in items:
        key = item.partition("=")[0].strip()
        if key.split(".")[0] in ("zenoh", "keys"):
            raise ValueError(f"--set {key}: the demo sets zenoh.* and keys.* itself")


def live_hint(label: str, scene: str, picture: Path, mount_height_m: float, *, raw: bool = False) -> str:
    """What a user can do to see a scene, said as its run starts: its service lives only for this
    run, on a port of its own, so the hint names the picture it leaves and the commands that drive
    the same scene into a service of the user's own, watched live: the drive as a bag
    (``demo --bag``, clouds in the LiDAR frame ``lidar``, ``mount_height_m`` above ``base_link``),
    a service with that extrinsic, ``view``, and ``replay --publish``. A ``raw`` scene's bag holds
    whole scans, and ``demo --bag`` writes the configuration that segments them beside it."""
    bag = f"{scene}-drive"
    start = (f"{label}: this run's service lives only while it runs; its map goes to {picture}. To watch the "
             f"drive live, in three terminals: `slopemap demo --scenes {scene} --bag {bag}` once, then ")
    if raw:
        return (start + f"`slopemap serve --config {bag}.toml`, `slopemap view` (open http://127.0.0.1:8090/) "
                f"and `slopemap replay {bag} --publish --config {bag}.toml`")
    return (start + f"`slopemap serve --set 'input.extrinsics.lidar.translation=[0, 0, {mount_height_m:g}]'`, "
            f"`slopemap view` (open http://127.0.0.1:8090/) and `slopemap replay {bag} --publish`")


def frame_count(seconds: float, rate_hz: float) -> int:
    """Clouds in a drive of ``seconds`` (as :meth:`slopemap_lab.sim.drive.Drive.frames` counts them)."""
    period = int(round(1e9 / rate_hz))
    return int(math.floor(seconds * 1e9 / period + 1e-9)) + 1


@dataclasses.dataclass
class Options:
    """What every scene's drive shares."""

    seconds: float | None
    speed_mps: float
    rate_hz: float
    pose_rate_hz: float
    lidar: LidarOptions
    cdr: bool
    radius_m: float
    seed: int
    scale: int
    startup_timeout_s: float
    config_file: str | None
    user_sets: list[str]
    out: Path


class SceneRun:
    """Start a service for one scene, drive it, fetch and score the map, stop the service.

    Args:
        name: the scene (:data:`DEMO_SCENES`).
        opts: what every scene's drive shares.
        progress: told ``start(label, clouds)``, ``update(done)``, ``note(text)``, ``finish(note)`` and
            ``abort()``
            (a :class:`slopemap.cli.progress.Progress`, say).
        label: the scene's label in the progress lines.
    """

    def __init__(self, name: str, opts: Options, progress: Any, label: str) -> None:
        self.name = name
        self.opts = opts
        self.progress = progress
        self.label = label
        self.ns = f"demo/{name}"
        self.log_name = name
        self.run_sets: tuple[str, ...] = ()  # --set items of this job's service (a closed-loop run's limits)
        self.loaded: Loaded | None = None  # the configuration, as the service loads it

    def service_flags(self, port: int) -> list[str]:
        # The job's own settings go before the user's, so a user's --set still wins.
        return serve_flags(self.ns, port, [*self.run_sets, *self.opts.user_sets], self.opts.config_file,
                           STATUS_PERIOD_S)

    def picture_name(self) -> str:
        """The file name of the picture this run leaves in the output folder."""
        return f"{self.name}.png"

    def load_config(self, port: int) -> Any:
        """The service's configuration, loaded here the way ``serve`` loads it from its flags."""
        flags = self.service_flags(port)
        dotted = dict(parse_set(flags[i + 1]) for i, f in enumerate(flags) if f == "--set")
        dotted.update({"zenoh.mode": "peer", "zenoh.listen": [loopback_endpoint(port)], "keys.ns": self.ns})
        return load(file=self.opts.config_file, flags=dotted)

    def run(self) -> dict[str, Any]:
        logs = self.opts.out / "logs"
        logs.mkdir(parents=True, exist_ok=True)
        log_path = logs / f"{self.log_name}-service.log"
        t0 = time.monotonic()
        for attempt in range(3):  # the free port can be taken between our check and the service's bind
            port = free_loopback_port()
            local_error: ConfigError | None = None
            try:
                self.loaded = self.load_config(port)
                keys = self.loaded.config.keys.resolved()
            except ConfigError as exc:  # the service is the authority: let it say why it refuses
                local_error = exc
                keys = KeysSection(ns=self.ns).resolved()
            try:
                proc = ServiceProcess(self.service_flags(port), log_path)
            except OSError as exc:
                raise DemoError(f"cannot start the service ({sys.executable}): {exc}") from None
            try:
                vehicle = Vehicle(loopback_endpoint(port), keys, cdr=self.opts.cdr)
            except BaseException:
                proc.stop()
                raise
            try:
                vehicle.wait_alive(self.opts.startup_timeout_s, proc)
                break
            except BaseException as exc:
                vehicle.close()
                proc.stop()
                if attempt < 2 and isinstance(exc, DemoError) and "in use" in str(exc).lower():
                    continue
                raise
        startup_s = time.monotonic() - t0
        self.progress.note(live_hint(self.label, self.name, self.opts.out / self.picture_name(),
                                     self.opts.lidar.mount_height_m, raw=self.name in RAW_SCENES))
        try:
            if local_error is not None:
                raise DemoError(f"the service accepted a configuration the demo cannot load: {local_error}")
            result = self._drive_and_score(proc, vehicle)
        finally:
            vehicle.close()
            code = proc.stop()
        result["service"] = {"command": ["python", "-m", "slopemap", "serve", *proc.flags],
                             "endpoint": loopback_endpoint(port), "ns": self.ns, "startup_s": startup_s,
                             "exit_code": code, "log": str(log_path)}
        return result

    def _drive_and_score(self, proc: Any, vehicle: Any) -> dict[str, Any]:
        cfg = self.loaded.config
        opts = self.opts
        scene = get_scene(self.name)
        start_ns = time.time_ns() // 1_000_000 * 1_000_000
        drive = Drive(scene, speed_mps=opts.speed_mps, lidar=opts.lidar, lidar_rate_hz=opts.rate_hz,
                      seed=opts.seed, start_ns=start_ns)
        seconds = drive.duration_s if opts.seconds is None else min(opts.seconds, drive.duration_s)
        total = frame_count(seconds, opts.rate_hz)
        core = cfg.core
        off_params = dataclasses.replace(core, lethal=dataclasses.replace(core.lethal, vegetation_filter=False))
        twin = SlopeMapper(off_params)
        twin_snap = None
        # The paper's vegetation rule beside the service's, on the same clouds (the demo reports both).
        paper_params = dataclasses.replace(core, lethal=dataclasses.replace(core.lethal, vegetation_rule="paper"))
        paper_twin = SlopeMapper(paper_params)
        paper_snap = None
        map_frame, vehicle_frame = cfg.input.map_frame, cfg.input.vehicle_frame
        pose_period = int(round(1e9 / opts.pose_rate_hz))
        next_pose_ns = start_ns
        sent = poses_sent = 0
        cast_s = wait_s = 0.0
        self.progress.start(self.label, total)
        cloud_period = int(round(1e9 / opts.rate_hz))
        frames = drive.frames(seconds)
        try:
            for k in range(total + 1):
                # Poses stream while the LiDAR turns: up to the first one at or after the coming cloud's
                # stamp, so the service can interpolate there. Zenoh may deliver a large cloud ahead of
                # small samples published just before it, so the poses go out before the ray-cast and the
                # cloud waits until the service's Status has counted them.
                upto = start_ns + k * cloud_period + pose_period
                while k < total and next_pose_ns < upto:
                    vehicle.put_pose(drive.reported_pose(next_pose_ns), map_frame)
                    next_pose_ns += pose_period
                    poses_sent += 1
                t = time.perf_counter()
                frame = next(frames, None)  # the ray-cast: overlaps the service's work on the previous cloud
                cast_s += time.perf_counter() - t
                if frame is None:
                    break
                t = time.perf_counter()
                self._handled(proc, vehicle, sent, poses_sent)
                wait_s += time.perf_counter() - t
                true_pose = drive.true_pose(frame.stamp_ns)
                payload = vehicle.encode_cloud(to_frame(frame.xyz, true_pose).astype(np.float32), frame.roughness,
                                               frame.stamp_ns, vehicle_frame)
                vehicle.put_cloud(payload)
                sent += 1
                # The twin maps what the service receives: the decoded cloud placed with the reported pose.
                cloud = wire.decode_cloud(payload, "application/cdr" if opts.cdr else "application/msgpack",
                                          roughness_field=cfg.input.roughness_field)
                reported = drive.reported_pose(frame.stamp_ns)
                placed = transform_points(cloud.xyz, reported)
                twin_snap = twin.update(placed, cloud.roughness, reported)
                paper_snap = paper_twin.update(placed, cloud.roughness, reported)
                self.progress.update(sent)
            status = self._handled(proc, vehicle, sent, poses_sent)
        except BaseException:
            self.progress.abort()
            raise
        gridmap = self._fetch_map(vehicle, status)
        counters = dict(status.counters)
        processed = counters.get("clouds_processed", 0)
        result = self._score(scene, gridmap, twin_snap, off_params)
        paper = score(paper_snap, scene, paper_params, radius_m=self.opts.radius_m)
        result["lethal_recall_paper_filter"] = paper["lethal_recall"]
        result["false_lethal_veg_paper_m2"] = paper["false_lethal_veg_m2"]
        result.update({
            "frames": sent, "poses": poses_sent, "drive_s": seconds,
            "clouds_processed": processed,
            "clouds_dropped_overload": counters.get("clouds_dropped_overload", 0),
            "clouds_rejected": {k[len("clouds_rejected_"):]: v for k, v in counters.items()
                                if k.startswith("clouds_rejected_") and v},
            "update_ms_p50": status.update_ms.p50, "update_ms_p95": status.update_ms.p95,
            "update_ms_max": status.update_ms.max, "service_last_error": status.last_error,
            "map_seq": gridmap.seq, "raycast_s": cast_s, "waited_for_service_s": wait_s,
            "raycast_ms_per_cloud": 1e3 * cast_s / max(1, sent),
        })
        note = (f"IoU {result['lethal_iou']:.3f}, update p50 {status.update_ms.p50 or 0:.1f} ms"
                if math.isfinite(result["lethal_iou"]) else f"update p50 {status.update_ms.p50 or 0:.1f} ms")
        if processed < sent:
            note += f"; the service mapped only {processed} of {sent} clouds"
        self.progress.finish(note)
        self._render(scene, gridmap, twin_snap, result)
        return result

    @property
    def what(self) -> str:
        """The job's name in error messages."""
        return f"scene {self.name}"

    def _handled(self, proc: Any, vehicle: Any, sent: int, poses: int) -> Any:
        """The Status once the service has handled ``sent`` clouds and ``poses`` poses; DemoError
        if it dies, loses its token or stops handling them for 30 s."""
        alive = lambda: proc.poll() is None and not vehicle.token_lost  # noqa: E731
        status = vehicle.status.wait_handled(sent, 30.0, alive, poses=poses)
        if status is None:
            raise self._stalled(proc, vehicle, sent)
        return status

    def _fetch_map(self, vehicle: Any, status: Any) -> Any:
        """The service's latest map, decoded; DemoError saying why when there is none."""
        payload, reason = vehicle.get_latest()
        if payload is None:
            raise DemoError(f"{self.what} produced no map: {reason}"
                            + (f" (service's last error: {status.last_error})" if status.last_error else ""))
        try:
            return wire.decode_grid_map_msgpack(payload)
        except wire.WireError as exc:
            raise DemoError(f"{self.what}: the map from the service does not decode: {exc}") from None

    def _stalled(self, proc: Any, vehicle: Any, sent: int) -> Exception:
        if proc.poll() is not None:
            return DemoError(proc.exit_report(f"the service died during scene {self.name}"))
        if vehicle.token_lost:
            return DemoError(f"the service's liveliness token vanished during scene {self.name}; its log "
                             f"{proc.log_path}:\n{proc.log_tail()}")
        watch = vehicle.status
        handled = watch.handled(watch.latest)
        bad = (f", {watch.bad} that do not decode ({watch.bad_reason}: is the service another version?)"
               if watch.bad else "")
        return DemoError(f"the service stopped handling clouds during scene {self.name} ({handled} of {sent} "
                         f"handled after 30 s; {watch.count} Status messages seen{bad}); its log "
                         f"{proc.log_path}:\n{proc.log_tail()}")

    def _score(self, scene: Any, gridmap: Any, twin_snap: Any, off_params: Any) -> dict[str, Any]:
        core = self.loaded.config.core
        lp = core.lethal
        layers = dict(wire.grid_map_arrays(gridmap))
        r = gridmap.resolution
        ix0, iy0 = int(round(gridmap.origin.x / r)), int(round(gridmap.origin.y / r))
        shape = tuple(gridmap.shape)
        truth = scene.truth(ix0, iy0, shape, r, lp.lethal_slope_deg)
        vx, vy = gridmap.vehicle.position.x, gridmap.vehicle.position.y
        scored = metrics.Disc(r, (gridmap.origin.x, gridmap.origin.y), (vx, vy), self.opts.radius_m)
        on = metrics.evaluate(layers, truth, scored, lethal_slope_deg=lp.lethal_slope_deg,
                              kernel_cells=lp.kernel_cells(r))
        disc = scored.mask(shape)
        d = metrics.direction_error_deg(layers["slope_dir"], truth["slope_dir"], truth["slope"], disc)
        off = score(twin_snap, scene, off_params, radius_m=self.opts.radius_m)
        out: dict[str, Any] = dict(on)
        out.update({
            "dir_err_cells": d["cells"],
            "canopy_m2": float((disc & (truth["vegetation"] == 1)).sum()) * r * r,
            "lethal_precision_filter_off": off["lethal_precision"],
            "lethal_recall_filter_off": off["lethal_recall"],
            "lethal_iou_filter_off": off["lethal_iou"],
            "false_lethal_veg_off_m2": off["false_lethal_veg_m2"],
            # the same figure derived from the service's own slope layer (candidates opened and closed)
            "false_lethal_veg_off_from_service_slope_m2": on.get("false_lethal_veg_unfiltered_m2"),
        })
        fon, foff = out["false_lethal_veg_m2"], out["false_lethal_veg_off_m2"]
        out["veg_filter_removed_fraction"] = 1.0 - fon / foff if foff else math.nan
        # The filter leaves the slope layer alone: the twin's must be the service's, cell for cell.
        same_lattice = (twin_snap.origin_ix, twin_snap.origin_iy, twin_snap.shape) == (ix0, iy0, shape)
        if same_lattice:
            a, b = layers["slope"], twin_snap.layers["slope"]
            fa, fb = np.isfinite(a), np.isfinite(b)
            both = fa & fb
            out["twin_slope_unknown_mismatch_cells"] = int((fa != fb).sum())
            out["twin_slope_max_diff_deg"] = (float(np.degrees(np.abs(a[both].astype(np.float64)
                                                                      - b[both]).max())) if both.any() else 0.0)
        else:
            out["twin_slope_unknown_mismatch_cells"] = None
            out["twin_slope_max_diff_deg"] = None
        out["twin_same_lattice"] = same_lattice
        self._truth, self._layers = truth, layers
        return out

    def _render(self, scene: Any, gridmap: Any, twin_snap: Any, result: dict[str, Any]) -> None:
        lp = self.loaded.config.core.lethal
        r = gridmap.resolution
        v = gridmap.vehicle
        rc = ((v.position.y - gridmap.origin.y) / r - 0.5, (v.position.x - gridmap.origin.x) / r - 0.5)
        yaw = quaternion_yaw((v.orientation.x, v.orientation.y, v.orientation.z, v.orientation.w))
        scale = self.opts.scale
        iou = result["lethal_iou"]
        iou_text = f", lethal IoU {iou:.3f}" if math.isfinite(iou) else ""
        decor = render.Decor(scale=scale, legend=True, vehicle_rc=rc, vehicle_yaw_rad=yaw, resolution_m=r)
        panels = [
            render.render_map(self._layers, dataclasses.replace(decor, title=f"{self.name}: service map{iou_text}"),
                              lethal_slope_deg=lp.lethal_slope_deg),
            render.render_map(dict(twin_snap.layers),
                              dataclasses.replace(decor, title="vegetation filter off (in-process)"),
                              lethal_slope_deg=lp.lethal_slope_deg),
            render.render_map(self._truth, dataclasses.replace(decor, title="truth (green: canopy)"),
                              lethal_slope_deg=lp.lethal_slope_deg, canopy_tint=True),
        ]
        path = self.opts.out / f"{self.name}.png"
        render.write_png(str(path), render.hstack_panels(panels))
        result["png"] = str(path)
        if "headings_blocked" in self._layers:  # what a vehicle may do, with core.traverse on
            roses = render.render_heading_roses(
                self._layers, self.loaded.config.core.traverse.heading_bins,
                render.Decor(scale=scale, title=self.name, legend=True, resolution_m=r),
                lethal_slope_deg=lp.lethal_slope_deg, every_cells=6)
            path = self.opts.out / f"{self.name}-headings.png"
            render.write_png(str(path), roses)
            result["headings_png"] = str(path)
