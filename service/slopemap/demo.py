"""`slopemap demo`: drive the simulated scenes through the running service and report how good the
maps are.

Per scene, two Zenoh participants:

- the service, ``python -m slopemap.cli serve`` in its own process, peer mode, listening on
  ``tcp/127.0.0.1:<free port>`` with multicast scouting off, keys under ``demo/<scene>``;
- the simulated vehicle, a peer session in this process that connects to that endpoint. It
  ray-casts a LiDAR over the scene while driving its path, publishes poses at ``--pose-rate``
  and ground clouds (with roughness, in the vehicle frame, so the service places them with the
  pose it interpolates at the cloud's stamp) at ``--rate``, then ``get``s the map from
  ``demo/<scene>/slope_map/latest`` and scores it against the scene's truth.

One service per scene (rather than one service reset between scenes) keeps each scene's map,
counters and update times its own, with nothing to reset and no stale map to read by mistake;
starting a service costs about a second.

The vehicle waits, before each cloud, until the service's Status shows the previous one handled,
so no cloud is dropped for overload and the service maps exactly the clouds the in-process
twin (a :class:`SlopeMapper` with ``vegetation_filter = false``, fed the same decoded clouds and
poses) maps; the twin gives the "without the filter" figures, and since the filter does not touch
the slope layer, its slope layer must equal the service's, which the report checks.

Outputs in ``--out``: ``<scene>.png`` (service map | filter off | truth, the paper's colours),
``report.json``, ``report.txt`` (the printed table and acceptance lines), ``config.toml`` (the
service's configuration) and ``logs/<scene>-service.log``.

Exit codes: 0 all acceptance checks passed (or were skipped), 1 a check failed, 2 bad arguments,
3 the service failed to start or died, or a scene produced no map.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
import types
from pathlib import Path
from typing import Any, TextIO

#: The paper's section 4 scenes, in its order.
DEMO_SCENES = ("street", "slopes", "berms", "cluttered", "ridge", "vegetation")
#: How often the service publishes Status during the demo: the vehicle paces itself on it.
STATUS_PERIOD_S = 0.05
EXIT_CHECK_FAILED, EXIT_USAGE, EXIT_SERVICE = 1, 2, 3


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenes", default=",".join(DEMO_SCENES), metavar="A,B",
                        help=f"scenes to drive, comma-separated (default: all: {','.join(DEMO_SCENES)})")
    parser.add_argument("--seconds", type=float, default=None, metavar="S",
                        help="drive at most this long per scene, simulated s (default: the whole path)")
    parser.add_argument("--speed", type=float, default=3.0, metavar="M/S", help="vehicle speed, m/s (default 3)")
    parser.add_argument("--rate", type=float, default=5.0, metavar="HZ",
                        help="LiDAR revolutions (clouds) per simulated second (default 5)")
    parser.add_argument("--pose-rate", type=float, default=50.0, metavar="HZ",
                        help="poses per simulated second (default 50)")
    parser.add_argument("--azimuth-step", type=float, default=0.4, metavar="DEG",
                        help="LiDAR horizontal step, deg (default 0.4; the ray-cast cost grows as 1/step)")
    parser.add_argument("--rings", type=int, default=64, help="LiDAR rings (default 64)")
    parser.add_argument("--format", choices=("msgpack", "cdr"), default="msgpack", dest="wire_format",
                        help="input encoding: msgpack GroundCloud/Pose or ROS 2 CDR PointCloud2/PoseStamped")
    parser.add_argument("--radius", type=float, default=20.0, metavar="M",
                        help="score the cells within this distance of the vehicle's final position, m (default 20)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the LiDAR noise (default 0)")
    parser.add_argument("--scale", type=int, default=3, help="PNG pixels per cell (default 3)")
    parser.add_argument("--out", default="demo-out", metavar="DIR", help="output folder (default demo-out/)")
    parser.add_argument("--startup-timeout", type=float, default=30.0, metavar="S",
                        help="how long to wait for the service to come up, s (default 30)")
    g = parser.add_argument_group("service configuration (passed to `slopemap serve`; the demo sets zenoh.* "
                                  "and keys.* itself)")
    g.add_argument("--config", metavar="FILE", help="TOML configuration file for the service")
    g.add_argument("--set", metavar="KEY=VALUE", action="append", default=[], dest="set_values",
                   help="any dotted key, e.g. core.lethal.lethal_slope_deg=20; repeatable")


# ------------------------------------------------------------------------------------------ progress


class Progress:
    """A progress bar on a TTY (redrawn in place); plain lines at 0, 25, 50, 75 % otherwise."""

    def __init__(self, stream: TextIO, width: int = 28) -> None:
        self.stream = stream
        self.tty = bool(getattr(stream, "isatty", lambda: False)())
        self.width = width
        self._label = ""
        self._total = 1
        self._t0 = 0.0
        self._quarter = -1

    def start(self, label: str, total: int) -> None:
        self._label, self._total, self._t0, self._quarter = label, max(1, total), time.monotonic(), -1
        self.update(0)

    def update(self, done: int) -> None:
        elapsed = time.monotonic() - self._t0
        if self.tty:
            filled = int(self.width * done / self._total)
            bar = "#" * filled + "." * (self.width - filled)
            self.stream.write(f"\r{self._label} [{bar}] {done}/{self._total} clouds {elapsed:5.1f} s")
            self.stream.flush()
            return
        quarter = 4 * done // self._total
        if quarter > self._quarter and done < self._total:
            self._quarter = quarter
            self.stream.write(f"{self._label}: {done}/{self._total} clouds, {elapsed:.1f} s\n")
            self.stream.flush()

    def finish(self, note: str) -> None:
        elapsed = time.monotonic() - self._t0
        if self.tty:
            self.stream.write("\r\033[K")
        self.stream.write(f"{self._label}: {self._total}/{self._total} clouds in {elapsed:.1f} s; {note}\n")
        self.stream.flush()

    def abort(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


# ------------------------------------------------------------------------------------------ helpers


def parse_scenes(text: str) -> list[str]:
    """Scene names from ``a,b`` (``all`` = every demo scene); ValueError naming a bad one."""
    from slopemap.sim.scenes import SCENES

    names = [n.strip() for n in text.split(",") if n.strip()]
    if names == ["all"]:
        return list(DEMO_SCENES)
    if not names:
        raise ValueError("--scenes is empty")
    for n in names:
        if n not in SCENES or n == "plane":
            raise ValueError(f"unknown scene {n!r}; choose from {', '.join(DEMO_SCENES)}")
    return list(dict.fromkeys(names))


def check_user_sets(items: list[str]) -> None:
    """The demo owns the zenoh and keys sections (loopback endpoints, a namespace per scene)."""
    for item in items:
        key = item.partition("=")[0].strip()
        if key.split(".")[0] in ("zenoh", "keys"):
            raise ValueError(f"--set {key}: the demo sets zenoh.* and keys.* itself")


def to_vehicle_frame(xyz_map: Any, pose: Any) -> Any:
    """Map-frame points ``(N, 3)`` into the frame of ``pose`` (the inverse of
    :func:`slopemap.core.pose.transform_points`), float32."""
    import numpy as np

    r = pose.rotation_matrix()
    return ((np.asarray(xyz_map, dtype=np.float64) - np.asarray(pose.position)) @ r).astype(np.float32)


def frame_count(seconds: float, rate_hz: float) -> int:
    """Clouds in a drive of ``seconds`` (as :meth:`slopemap.sim.drive.Drive.frames` counts them)."""
    period = int(round(1e9 / rate_hz))
    return int(math.floor(seconds * 1e9 / period + 1e-9)) + 1


def yaw_of(q: Any) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


@dataclasses.dataclass
class Options:
    """What every scene's drive shares."""

    seconds: float | None
    speed_mps: float
    rate_hz: float
    pose_rate_hz: float
    lidar: Any
    cdr: bool
    radius_m: float
    seed: int
    scale: int
    startup_timeout_s: float
    config_file: str | None
    user_sets: list[str]
    out: Path


# ------------------------------------------------------------------------------------------ one scene


class SceneRun:
    """Start a service for one scene, drive it, fetch and score the map, stop the service."""

    def __init__(self, name: str, opts: Options, progress: Progress, label: str) -> None:
        self.name = name
        self.opts = opts
        self.progress = progress
        self.label = label
        self.ns = f"demo/{name}"
        self.loaded: Any = None  # the configuration, as the service loads it

    def service_flags(self, port: int) -> list[str]:
        from slopemap.demo_service import serve_flags

        return serve_flags(self.ns, port, self.opts.user_sets, self.opts.config_file, STATUS_PERIOD_S)

    def load_config(self, port: int) -> Any:
        """The service's configuration, loaded here the way ``serve`` loads it."""
        from slopemap.configcli import load_from_args
        from slopemap.demo_service import endpoint

        flags = self.service_flags(port)
        sets = [flags[i + 1] for i, f in enumerate(flags) if f == "--set"]
        args = types.SimpleNamespace(config=self.opts.config_file, set_values=sets, mode="peer",
                                     listen=[endpoint(port)], ns=self.ns, connect=None, zenoh_config=None)
        return load_from_args(args)

    def run(self) -> dict[str, Any]:
        from slopemap.config import ConfigError, KeysSection
        from slopemap.demo_service import DemoError, ServiceProcess, Vehicle, endpoint, free_port

        logs = self.opts.out / "logs"
        logs.mkdir(parents=True, exist_ok=True)
        log_path = logs / f"{self.name}-service.log"
        t0 = time.monotonic()
        for attempt in range(3):  # the free port can be taken between our check and the service's bind
            port = free_port()
            local_error: ConfigError | None = None
            try:
                self.loaded = self.load_config(port)
                keys = self.loaded.config.keys.resolved()
            except ConfigError as exc:  # the service is the authority: let it say why it refuses
                local_error = exc
                keys = KeysSection(ns=self.ns).resolved()
            proc = ServiceProcess(self.service_flags(port), log_path)
            try:
                vehicle = Vehicle(endpoint(port), keys, cdr=self.opts.cdr)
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
        try:
            if local_error is not None:
                raise DemoError(f"the service accepted a configuration the demo cannot load: {local_error}")
            result = self._drive_and_score(proc, vehicle)
        finally:
            vehicle.close()
            code = proc.stop()
        result["service"] = {"command": ["python", "-m", "slopemap.cli", "serve", *proc.flags],
                             "endpoint": endpoint(port), "ns": self.ns, "startup_s": startup_s,
                             "exit_code": code, "log": str(log_path)}
        return result

    def _drive_and_score(self, proc: Any, vehicle: Any) -> dict[str, Any]:
        from slopemap import wire
        from slopemap.core.mapper import SlopeMapper
        from slopemap.core.pose import transform_points
        from slopemap.demo_service import DemoError
        from slopemap.sim.drive import Drive
        from slopemap.sim.scenes import get_scene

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
        map_frame, vehicle_frame = cfg.input.map_frame, cfg.input.vehicle_frame
        pose_period = int(round(1e9 / opts.pose_rate_hz))
        next_pose_ns = start_ns
        sent = poses_sent = 0
        cast_s = wait_s = 0.0
        alive = lambda: proc.poll() is None and not vehicle.token_lost  # noqa: E731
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
                if vehicle.status.wait_handled(sent, 30.0, alive, poses=poses_sent) is None:
                    raise self._stalled(proc, vehicle, sent)
                wait_s += time.perf_counter() - t
                true_pose = drive.true_pose(frame.stamp_ns)
                payload = vehicle.encode_cloud(to_vehicle_frame(frame.xyz, true_pose), frame.roughness,
                                               frame.stamp_ns, vehicle_frame)
                vehicle.put_cloud(payload)
                sent += 1
                # The twin maps what the service receives: the decoded cloud placed with the reported pose.
                cloud = wire.decode_cloud(payload, "application/cdr" if opts.cdr else "application/msgpack",
                                          roughness_field=cfg.input.roughness_field)
                reported = drive.reported_pose(frame.stamp_ns)
                twin_snap = twin.update(transform_points(cloud.xyz, reported), cloud.roughness, reported)
                self.progress.update(sent)
            status = vehicle.status.wait_handled(sent, 30.0, alive, poses=poses_sent)
            if status is None:
                raise self._stalled(proc, vehicle, sent)
        except BaseException:
            self.progress.abort()
            raise
        payload, reason = vehicle.get_latest()
        if payload is None:
            raise DemoError(f"scene {self.name} produced no map: {reason}"
                            + (f" (service's last error: {status.last_error})" if status.last_error else ""))
        try:
            gridmap = wire.decode_gridmap(payload)
        except wire.WireError as exc:
            raise DemoError(f"scene {self.name}: the map from the service does not decode: {exc}") from None
        counters = dict(status.counters)
        processed = counters.get("clouds_processed", 0)
        result = self._score(scene, gridmap, twin_snap, off_params)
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

    def _stalled(self, proc: Any, vehicle: Any, sent: int) -> Exception:
        from slopemap.demo_service import DemoError

        if proc.poll() is not None:
            return proc.died(f"the service died during scene {self.name}")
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
        import numpy as np

        from slopemap import wire
        from slopemap.sim import metrics
        from slopemap.sim.run import score

        core = self.loaded.config.core
        lp = core.lethal
        layers = dict(wire.gridmap_arrays(gridmap))
        r = gridmap.resolution
        ix0, iy0 = int(round(gridmap.origin.x / r)), int(round(gridmap.origin.y / r))
        shape = tuple(gridmap.shape)
        truth = scene.truth(ix0, iy0, shape, r, lp.lethal_slope_deg)
        vx, vy = gridmap.vehicle.position.x, gridmap.vehicle.position.y
        on = metrics.evaluate(layers, truth, resolution_m=r, origin_m=(gridmap.origin.x, gridmap.origin.y),
                              vehicle_xy=(vx, vy), radius_m=self.opts.radius_m,
                              lethal_slope_deg=lp.lethal_slope_deg, kernel_cells=lp.kernel_cells(r))
        disc = metrics.disc_mask(shape, r, (gridmap.origin.x, gridmap.origin.y), (vx, vy), self.opts.radius_m)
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
        import numpy as np

        from slopemap import render

        lp = self.loaded.config.core.lethal
        r = gridmap.resolution
        v = gridmap.vehicle
        rc = ((v.position.y - gridmap.origin.y) / r - 0.5, (v.position.x - gridmap.origin.x) / r - 0.5)
        yaw = yaw_of(v.orientation)
        scale = self.opts.scale
        iou = result["lethal_iou"]
        iou_text = f", lethal IoU {iou:.3f}" if math.isfinite(iou) else ""
        panels = [
            render.render_map(self._layers, lethal_slope_deg=lp.lethal_slope_deg, scale=scale, vehicle_rc=rc,
                              vehicle_yaw_rad=yaw, title=f"{self.name}: service map{iou_text}", legend=True),
            render.render_map(dict(twin_snap.layers), lethal_slope_deg=lp.lethal_slope_deg, scale=scale,
                              vehicle_rc=rc, vehicle_yaw_rad=yaw, title="vegetation filter off (in-process)",
                              legend=True),
            render.render_map(self._truth, lethal_slope_deg=lp.lethal_slope_deg, scale=scale, vehicle_rc=rc,
                              vehicle_yaw_rad=yaw, title="truth (green: canopy)", legend=True,
                              canopy_tint=True),
        ]
        h = max(p.shape[0] for p in panels)
        gap = np.full((h, 6, 3), 255, np.uint8)
        padded = [np.vstack([p, np.full((h - p.shape[0], p.shape[1], 3), 255, np.uint8)]) for p in panels]
        image = np.hstack([padded[0], gap, padded[1], gap, padded[2]])
        path = self.opts.out / f"{self.name}.png"
        render.write_png(str(path), image)
        result["png"] = str(path)


# ------------------------------------------------------------------------------------------ the command


def run(args: argparse.Namespace) -> int:
    from slopemap import demo_report as R
    from slopemap.config import to_toml
    from slopemap.demo_service import DemoError
    from slopemap.sim.lidar import LidarOptions

    try:
        scenes = parse_scenes(args.scenes)
        check_user_sets(args.set_values)
        for name, value in (("--speed", args.speed), ("--rate", args.rate), ("--pose-rate", args.pose_rate),
                            ("--radius", args.radius)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be > 0, got {value:g}")
        if args.seconds is not None and not (math.isfinite(args.seconds) and args.seconds >= 0):
            raise ValueError(f"--seconds must be >= 0, got {args.seconds:g}")
        if args.scale < 1:
            raise ValueError(f"--scale must be >= 1, got {args.scale}")
        lidar = LidarOptions(rings=args.rings, azimuth_step_deg=args.azimuth_step)
    except ValueError as exc:
        print(f"slopemap demo: {exc}", file=sys.stderr)
        return EXIT_USAGE
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"slopemap demo: cannot create {out}: {exc.strerror}", file=sys.stderr)
        return EXIT_USAGE
    opts = Options(seconds=args.seconds, speed_mps=args.speed, rate_hz=args.rate, pose_rate_hz=args.pose_rate,
                   lidar=lidar, cdr=args.wire_format == "cdr", radius_m=args.radius, seed=args.seed,
                   scale=args.scale, startup_timeout_s=args.startup_timeout, config_file=args.config,
                   user_sets=list(args.set_values), out=out)
    progress = Progress(sys.stderr)
    t0 = time.monotonic()
    results: dict[str, dict[str, Any]] = {}
    settings = {
        "scenes": scenes, "seconds": args.seconds, "speed_mps": args.speed, "cloud_rate_hz": args.rate,
        "pose_rate_hz": args.pose_rate, "lidar": dataclasses.asdict(lidar), "input_format": args.wire_format,
        "cloud_frame": "vehicle frame (the service places clouds with the pose interpolated at their stamp)",
        "score_radius_m": args.radius, "seed": args.seed, "status_period_s": STATUS_PERIOD_S,
        "participants": "one `slopemap serve` process per scene (peer, listening on tcp/127.0.0.1:<free port>, "
                        "multicast scouting off, keys under demo/<scene>) and the vehicle's peer session in the "
                        "demo process connected to it",
        "filter_off": "an in-process SlopeMapper with core.lethal.vegetation_filter = false, fed the same decoded "
                      "clouds and poses as the service; the service runs with the configured filter",
        "pacing": "the vehicle publishes a cloud once the service's Status shows the previous one handled, so the "
                  "service and the in-process twin map the same clouds; simulated time, not wall time",
        "cost_note": f"the ray-cast of one {lidar.rings}-ring scan at {lidar.azimuth_step_deg:g} deg azimuth step "
                     "costs 0.1-0.4 s here, so the demo casts 5 clouds per simulated second rather than a real "
                     "LiDAR's 10-20",
    }
    report: dict[str, Any] = {"settings": settings, "acceptance_definition": R.ACCEPTANCE_TEXT, "scenes": results}
    error: str | None = None
    config_written = False
    try:
        for k, name in enumerate(scenes):
            label = f"[{k + 1}/{len(scenes)}] {name:<10}"
            run_ = SceneRun(name, opts, progress, label)
            results[name] = run_.run()
            if not config_written:
                header = ("# The configuration of the demo's services (this one served the first scene, "
                          f"{name}).\n# Every scene's service has the same, with its own keys.ns = "
                          "\"demo/<scene>\" and zenoh.listen = [\"tcp/127.0.0.1:<free port>\"].\n"
                          "# '# <source>' = default | file | env | flag\n")
                (out / "config.toml").write_text(header + to_toml(run_.loaded))
                config_written = True
    except DemoError as exc:
        error = str(exc)
    except KeyboardInterrupt:
        error = "interrupted"
    report["wall_s"] = time.monotonic() - t0
    checks = R.acceptance(results) if error is None else []
    report["acceptance"] = R.checks_json(checks)
    report["error"] = error
    (out / "report.json").write_text(json.dumps(R.json_safe(report), indent=2) + "\n")
    if error is not None:
        print(f"slopemap demo: {error}", file=sys.stderr)
        return EXIT_SERVICE if error != "interrupted" else 130
    text = [R.table(results), ""]
    text += [c.line() for c in checks]
    mismatched = [n for n, m in results.items() if m.get("twin_slope_max_diff_deg") not in (0.0, None)
                  or m.get("twin_slope_unknown_mismatch_cells")]
    text.append("")
    text.append("filter off: in-process SlopeMapper (vegetation_filter = false) fed the same clouds and poses; "
                + ("its slope layer equals the service's in every scene"
                   if not mismatched else f"its slope layer differs from the service's in {', '.join(mismatched)}"))
    text.append(f"clouds at {args.rate:g} Hz, poses at {args.pose_rate:g} Hz, {lidar.rings} rings at "
                f"{lidar.azimuth_step_deg:g} deg azimuth step, {args.speed:g} m/s; scored within "
                f"{args.radius:g} m of the final position; wall time {report['wall_s']:.1f} s")
    text.append(f"wrote {out}/: " + ", ".join(f"{n}.png" for n in results) + ", report.json, report.txt, "
                "config.toml, logs/")
    body = "\n".join(text)
    (out / "report.txt").write_text(body + "\n\nAcceptance: " + R.ACCEPTANCE_TEXT + "\n")
    print(body)
    return EXIT_CHECK_FAILED if any(c.failed for c in checks) else 0
