"""`slopemap snapshot`: fetch the latest map from a running service (one ``get``), then summarise it,
save the raw GridMap (``--raw``) and/or render it to a PNG (``--out``)."""

from __future__ import annotations

import argparse
import math

import numpy as np

from slopemap import wire
from slopemap.cli.errors import EXIT_FAILURE, EXIT_USAGE, fail
from slopemap.cli.flags import add_config_flags, load_client_config
from slopemap.cli.session import open_client_session
from slopemap.core.pose import quaternion_yaw

PROG = "slopemap snapshot"


def configure(parser: argparse.ArgumentParser) -> None:
    add_config_flags(parser)
    parser.add_argument("--out", metavar="PNG", help="render the map to this PNG file")
    parser.add_argument("--raw", metavar="FILE", help="write the GridMap reply as received (msgpack)")
    parser.add_argument("--layers", metavar="A,B", help="layers to fetch (default: all)")
    parser.add_argument("--scale", type=int, default=4, help="pixels per cell in the PNG (default 4)")
    parser.add_argument("--roses", type=int, nargs="?", const=8, default=None, metavar="CELLS",
                        help="draw the allowed headings (headings_blocked) as a rose every CELLS cells (default 8)")
    parser.add_argument("--timeout", type=float, default=5.0, metavar="S", help="query timeout, s (default 5)")


def run(args: argparse.Namespace) -> int:
    try:
        cfg, conf = load_client_config(args)
    except ValueError as exc:
        return fail(PROG, str(exc))
    from slopemap.client import ClientError
    from slopemap.client.query import latest_reply

    key = cfg.keys.resolved()["latest"]
    layer_names = [n.strip() for n in args.layers.split(",") if n.strip()] if args.layers else None
    session = open_client_session(PROG, conf)
    if session is None:
        return EXIT_FAILURE
    try:
        payload, meta = latest_reply(session, key, layers=layer_names, timeout_s=args.timeout)
    except ClientError as exc:
        return fail(PROG, str(exc), EXIT_FAILURE)
    finally:
        session.close()
    try:
        gridmap = wire.decode_gridmap(payload)
    except wire.WireError as exc:
        return fail(PROG, f"bad reply: {exc}", EXIT_FAILURE)
    layers = wire.gridmap_arrays(gridmap)
    rows, cols = gridmap.shape
    r = gridmap.resolution
    summary = [f"seq {gridmap.seq}", f"{rows}x{cols} cells of {r:g} m",
               f"origin ({gridmap.origin.x:.2f}, {gridmap.origin.y:.2f}) m"]
    if "slope" in layers:
        known = np.isfinite(layers["slope"])
        summary.append(f"slope known {known.mean() * 100:.1f}%")
        if known.any():
            summary.append(f"max slope {math.degrees(float(np.nanmax(layers['slope']))):.1f} deg")
    if "lethal" in layers:
        summary.append(f"lethal cells {int((layers['lethal'] == 1).sum())}")
    print("; ".join(summary))
    if args.raw:
        with open(args.raw, "wb") as fh:
            fh.write(payload)
        print(f"wrote {args.raw}")
    if args.out:
        from slopemap import render

        if "slope" not in layers and "lethal" not in layers:
            return fail(PROG, "--out needs the slope or lethal layer", EXIT_USAGE)
        v = gridmap.vehicle
        vehicle_rc = render.vehicle_cell((v.position.x, v.position.y), (gridmap.origin.x, gridmap.origin.y), r)
        q = v.orientation
        yaw = quaternion_yaw((q.x, q.y, q.z, q.w))
        if args.roses is not None:
            bins = meta.get("heading_bins")
            if "headings_blocked" not in layers or not isinstance(bins, int):
                return fail(PROG, "--roses needs the headings_blocked layer of a service with core.traverse on",
                            EXIT_USAGE)
            try:
                image = render.render_heading_roses(layers, bins, lethal_slope_deg=cfg.core.lethal.lethal_slope_deg,
                                                    scale=args.scale, every_cells=args.roses,
                                                    title=f"{key} seq {gridmap.seq}: allowed headings (green)")
            except ValueError as exc:
                return fail(PROG, f"--roses: {exc}", EXIT_USAGE)
        else:
            image = render.render_map(layers, lethal_slope_deg=cfg.core.lethal.lethal_slope_deg, scale=args.scale,
                                      vehicle_rc=vehicle_rc, vehicle_yaw_rad=yaw, title=f"{key} seq {gridmap.seq}",
                                      legend=True)
        render.write_png(args.out, image)
        print(f"wrote {args.out}")
    return 0
