"""`slopemap snapshot`: fetch the latest map from a running service (one ``get``), then summarise it,
save the raw GridMap (``--raw``) and/or render it to a PNG (``--out``)."""

from __future__ import annotations

import argparse
import math
import sys


def configure(parser: argparse.ArgumentParser) -> None:
    from slopemap.configcli import add_config_flags

    add_config_flags(parser)
    parser.add_argument("--out", metavar="PNG", help="render the map to this PNG file")
    parser.add_argument("--raw", metavar="FILE", help="write the GridMap reply as received (msgpack)")
    parser.add_argument("--layers", metavar="A,B", help="layers to fetch (default: all)")
    parser.add_argument("--scale", type=int, default=4, help="pixels per cell in the PNG (default 4)")
    parser.add_argument("--timeout", type=float, default=5.0, metavar="S", help="query timeout, s (default 5)")


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from slopemap import wire
    from slopemap.configcli import fail, load_client_config, open_session

    try:
        cfg, conf = load_client_config(args)
    except ValueError as exc:
        return fail("slopemap snapshot", str(exc))
    key = cfg.keys.resolved()["latest"]
    params = "format=msgpack" + (f";layers={args.layers}" if args.layers else "")
    session = open_session("slopemap snapshot", conf)
    if session is None:
        return 1
    try:
        replies = list(session.get(f"{key}?{params}", timeout=args.timeout))
    finally:
        session.close()
    payload = None
    for reply in replies:
        if reply.ok is not None:
            payload = reply.ok.payload.to_bytes()
            break
        print(f"slopemap snapshot: the service refused: {reply.err.payload.to_string()}", file=sys.stderr)
        return 1
    if payload is None:
        print(f"slopemap snapshot: no reply on {key} within {args.timeout:g} s", file=sys.stderr)
        return 1
    try:
        gridmap = wire.decode_gridmap(payload)
    except wire.WireError as exc:
        print(f"slopemap snapshot: bad reply: {exc}", file=sys.stderr)
        return 1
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
        try:
            from slopemap import render
        except ModuleNotFoundError:
            print("slopemap snapshot: rendering is not available in this build", file=sys.stderr)
            return 1
        if "slope" not in layers and "lethal" not in layers:
            print("slopemap snapshot: --out needs the slope or lethal layer", file=sys.stderr)
            return 2
        v = gridmap.vehicle
        vehicle_rc = ((v.position.y - gridmap.origin.y) / r - 0.5, (v.position.x - gridmap.origin.x) / r - 0.5)
        q = v.orientation
        yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
        image = render.render_map(layers, lethal_slope_deg=cfg.core.lethal.lethal_slope_deg, scale=args.scale,
                                  vehicle_rc=vehicle_rc, vehicle_yaw_rad=yaw, title=f"{key} seq {gridmap.seq}",
                                  legend=True)
        render.write_png(args.out, image)
        print(f"wrote {args.out}")
    return 0
