"""`slopemap demo`: drive the simulated scenes through the running service and report how good the
maps are (:mod:`slopemap_lab.demo`).

With ``--bag OUT`` it instead writes one scene's simulated drive as a rosbag2 bag (no service, no
scoring; :mod:`slopemap_lab.demo.bag`) for ``slopemap replay OUT``.

Exit codes: 0 all acceptance checks passed (or were skipped), 1 a check failed, 2 bad arguments,
3 the service failed to start or died, or a scene produced no map.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from slopemap.cli.errors import EXIT_FAILURE, fail
from slopemap.cli.numbers import at_least, positive
from slopemap.cli.progress import Progress
from slopemap.cli.signals import interrupt_on_signals

PROG = "slopemap demo"
#: The scene ``--bag`` writes when ``--scenes`` is not given: lethal berms either side of the path,
#: so the replayed map shows lethal cells, and 16 s of drive that ray-casts in about ten seconds.
BAG_SCENE = "berms"


#: the one-line help of the subcommand
HELP = "drive simulated scenes through the service and report metrics"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenes", default=None, metavar="A,B",
                        help="scenes to drive, comma-separated: street, slopes, berms, cluttered, ridge, vegetation "
                             "(the paper's, scored maps), street_objects (raw clouds the service segments) and test6, "
                             "hillside (closed loops: a planner drives on the live map, one run per planner setting); "
                             "default: all, in that order; with --bag, the "
                             f"first only, default {BAG_SCENE}")
    parser.add_argument("--bag", metavar="OUT",
                        help="only write one scene's simulated drive as a rosbag2 bag OUT (PointCloud2 clouds in "
                             "a sensor frame, Odometry poses, /tf_static), to try `slopemap replay OUT`; "
                             "--seconds, --speed, --rate, --azimuth-step, --rings and --seed apply")
    parser.add_argument("--seconds", type=float, default=None, metavar="S",
                        help="drive at most this long per scene or closed-loop run, simulated s (default: the whole "
                             "path; a closed loop until the goal, or 45 s)")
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


def run(args: argparse.Namespace) -> int:
    from slopemap_lab.demo.run import EXIT_USAGE, run_demo
    from slopemap_lab.demo.scene_run import Options, check_user_sets, parse_scenes
    from slopemap_lab.sim.lidar import LidarOptions

    try:
        default = BAG_SCENE if args.bag else "all"
        scenes = parse_scenes(default if args.scenes is None else args.scenes)
        check_user_sets(args.set_values)
        for flag, value, unit in (("--speed", args.speed, "m/s"), ("--rate", args.rate, "Hz"),
                                  ("--pose-rate", args.pose_rate, "Hz"), ("--radius", args.radius, "m"),
                                  ("--azimuth-step", args.azimuth_step, "deg"),
                                  ("--startup-timeout", args.startup_timeout, "s")):
            positive(flag, value, unit)
        at_least("--seconds", args.seconds, 0, "s")
        at_least("--rings", args.rings, 1)
        # 0.05 deg is 7200 rays a ring already, finer than any LiDAR; 1e-6 would ask for 172 GiB
        at_least("--azimuth-step", args.azimuth_step, 0.05, "deg")
        at_least("--seed", args.seed, 0)
        at_least("--scale", args.scale, 1)
        lidar = LidarOptions(rings=args.rings, azimuth_step_deg=args.azimuth_step)
    except ValueError as exc:
        return fail(PROG, str(exc), EXIT_USAGE)
    if args.bag:
        return _write_bag(args, scenes, lidar)
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        return fail(PROG, f"cannot create {out}: {exc.strerror}", EXIT_USAGE)
    opts = Options(seconds=args.seconds, speed_mps=args.speed, rate_hz=args.rate, pose_rate_hz=args.pose_rate,
                   lidar=lidar, cdr=args.wire_format == "cdr", radius_m=args.radius, seed=args.seed,
                   scale=args.scale, startup_timeout_s=args.startup_timeout, config_file=args.config,
                   user_sets=list(args.set_values), out=out)
    with interrupt_on_signals():  # SIGTERM or SIGHUP as Ctrl-C: each run's service stops with the demo
        outcome = run_demo(scenes, opts, Progress(sys.stderr))
    if outcome.error is not None:
        return fail(PROG, outcome.error, outcome.code)
    print(outcome.text)
    return outcome.code


def _write_bag(args: argparse.Namespace, scenes: list[str], lidar: object) -> int:
    from slopemap.bag import BagError
    from slopemap_lab.demo.bag import write_scene_bag
    from slopemap_lab.sim import Drive, get_scene

    if Path(args.bag).exists():  # said before the ray-cast starts, not after
        return fail(PROG, f"--bag: {args.bag} exists already; rosbag2 bags are never overwritten")
    if len(scenes) > 1:
        print(f"{PROG}: --bag writes one scene: {scenes[0]} (not {', '.join(scenes[1:])})", file=sys.stderr)
    from slopemap_lab.demo.raw_run import SETUPS, bag_config_toml
    from slopemap_lab.sim.objects import get_object_scene

    setup = SETUPS.get(scenes[0])
    config = Path(f"{args.bag}.toml") if setup is not None else None
    if config is not None and config.exists():
        return fail(PROG, f"--bag: {config} exists already; the configuration of the bag is not overwritten")
    try:
        if setup is None:
            vehicle = Drive(get_scene(scenes[0]), speed_mps=args.speed, lidar=lidar, lidar_rate_hz=args.rate,
                            seed=args.seed)
        else:  # whole scans, with the sensor and drive length of the scene
            vehicle = Drive(get_object_scene(setup.scene), speed_mps=args.speed, lidar=setup.lidar or lidar,
                            lidar_rate_hz=args.rate, seed=args.seed)
        seconds = args.seconds if args.seconds is not None or setup is None else setup.seconds
        counts = write_scene_bag(args.bag, vehicle, seconds=seconds, progress=Progress(sys.stderr),
                                 label=scenes[0], raw=setup is not None)
    except BagError as exc:  # OUT exists, or cannot be created: the user's choice of OUT
        return fail(PROG, f"--bag: {exc}")
    except OSError as exc:  # the disk, mid-way
        return fail(PROG, f"--bag {args.bag}: {exc.strerror or exc}", EXIT_FAILURE)
    topics = ", ".join(f"{topic} {n}" for topic, n in sorted(counts.items()))
    print(f"wrote {args.bag} (scene {scenes[0]}: {topics})")
    if config is not None:
        config.write_text(bag_config_toml(scenes[0]))
        print(f"wrote {config}: its scans are raw, segmented by the service with this configuration")
        print(f"try: slopemap replay {shlex.quote(str(args.bag))} --config {shlex.quote(str(config))}")
        return 0
    print(f"try: slopemap replay {shlex.quote(str(args.bag))}")
    return 0
