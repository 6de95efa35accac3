"""`slopemap snapshot`: fetch the latest map from a running service (one ``get``, repeated until the
service answers or ``--timeout``), then summarise it (with its age and whether it is stale), save
the raw GridMap (``--raw``) and/or render it to a PNG with a metre scale bar (``--out``): the
paper's colours with ``slope`` or ``lethal``, else ``cost``'s colours, else a grey ramp of the one
layer fetched."""

from __future__ import annotations

import argparse
import math

import numpy as np

from slopemap import wire
from slopemap.cli.errors import EXIT_FAILURE, EXIT_USAGE, fail
from slopemap.cli.flags import add_config_flags, load_client_config
from slopemap.cli.numbers import at_least, at_most, output_file, positive
from slopemap.cli.session import open_client_session
from slopemap.core.pose import quaternion_yaw

PROG = "slopemap snapshot"


def configure(parser: argparse.ArgumentParser) -> None:
    add_config_flags(parser, client=True)
    parser.add_argument("--out", metavar="PNG", help="render the map to this PNG file")
    parser.add_argument("--raw", metavar="FILE", help="write the GridMap reply as received (msgpack)")
    parser.add_argument("--layers", metavar="A,B", help="layers to fetch (default: all)")
    parser.add_argument("--scale", type=int, default=4, help="pixels per cell in the PNG (default 4)")
    parser.add_argument("--roses", type=int, nargs="?", const=8, default=None, metavar="CELLS",
                        help="draw the allowed headings (headings_blocked) as a rose every CELLS cells (default 8)")
    parser.add_argument("--timeout", type=float, default=5.0, metavar="S", help="query timeout, s (default 5)")


def _drawn_as(names: list[str]) -> str | None:
    """How ``--out`` draws these layers: ``"map"`` (paper colours), ``"cost"``, ``"layer"`` (the one
    layer as a grey ramp), or None when there is no one picture of them."""
    if "slope" in names or "lethal" in names:
        return "map"
    if "cost" in names:
        return "cost"
    return "layer" if len(names) == 1 else None


def _age(meta: dict, gridmap: object) -> tuple[str, bool | None]:
    """``("age 0.4 s", stale)`` from the reply's attachment, else from the GridMap's own fields
    (stale None: neither says)."""
    age = meta.get("age_s", getattr(gridmap, "age_s", None))
    stale = meta.get("stale", getattr(gridmap, "stale", None))
    text = f"age {age:.1f} s" if isinstance(age, (int, float)) and math.isfinite(age) else "age unknown"
    return text, None if stale is None else bool(stale)


def _service_threshold(meta: dict, local_deg: float) -> float:
    """The lethal slope the service decided the map with (its reply says it), else the local config's."""
    value = meta.get("lethal_slope_deg")
    if isinstance(value, (int, float)) and not isinstance(value, bool) and 0 < value < 90:
        return float(value)
    return local_deg


def run(args: argparse.Namespace) -> int:
    try:
        positive("--timeout", args.timeout, "s")
        at_least("--scale", args.scale, 1)
        # 1000 x 1000 cells at 32 px is a 1 GB picture already
        at_most("--scale", args.scale, 32, why="pixels per cell")
        at_least("--roses", args.roses, 1)
        output_file("--out", args.out, (".png",))
        output_file("--raw", args.raw)
        cfg, conf = load_client_config(args)
    except ValueError as exc:
        return fail(PROG, str(exc))
    from slopemap.client import ClientError
    from slopemap.client.query import latest_reply

    key = cfg.keys.resolved()["latest"]
    layer_names = [n.strip() for n in args.layers.split(",") if n.strip()] if args.layers else None
    if args.out and layer_names and args.roses is None and _drawn_as(layer_names) is None:
        # Said before the query: no reply could make a picture of these.
        return fail(PROG, f"--out draws slope or lethal, or cost, or any one layer; got {', '.join(layer_names)}")
    session = open_client_session(PROG, conf)
    try:
        payload, meta = latest_reply(session, key, layers=layer_names, timeout_s=args.timeout)
    except ClientError as exc:
        return fail(PROG, str(exc), EXIT_FAILURE)
    finally:
        session.close()
    try:
        gridmap = wire.decode_grid_map_msgpack(payload)
    except wire.WireError as exc:
        return fail(PROG, f"bad reply: {exc}", EXIT_FAILURE)
    layers = wire.grid_map_arrays(gridmap)
    rows, cols = gridmap.shape
    r = gridmap.resolution
    age_text, stale = _age(meta, gridmap)
    freshness = {True: " (stale: cost and lethal read as unknown)", False: " (fresh)", None: ""}[stale]
    summary = [f"seq {gridmap.seq}", age_text + freshness,
               f"{rows}x{cols} cells of {r:g} m",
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
        try:
            with open(args.raw, "wb") as fh:
                fh.write(payload)
        except OSError as exc:
            return fail(PROG, f"--raw {args.raw}: {exc.strerror or exc}", EXIT_FAILURE)
        print(f"wrote {args.raw}")
    if args.out:
        from slopemap import render

        drawn_as = _drawn_as(list(layers))
        if drawn_as is None and args.roses is None:
            return fail(PROG, f"--out draws slope or lethal, or cost, or any one layer; got {', '.join(layers)}")
        title = f"{key} seq {gridmap.seq}, {age_text}" + (", STALE" if stale else "")
        v = gridmap.vehicle
        vehicle_rc = render.vehicle_cell((v.position.x, v.position.y), (gridmap.origin.x, gridmap.origin.y), r)
        q = v.orientation
        yaw = quaternion_yaw((q.x, q.y, q.z, q.w))
        lethal_slope_deg = _service_threshold(meta, cfg.core.lethal.lethal_slope_deg)
        if args.roses is not None:
            bins = meta.get("heading_bins")
            if "headings_blocked" not in layers or not isinstance(bins, int):
                return fail(PROG, "--roses needs the headings_blocked layer of a service with core.traverse on",
                            EXIT_USAGE)
            try:
                image = render.render_heading_roses(
                    layers, bins, render.Decor(scale=args.scale, title=title, legend=True, resolution_m=r),
                    lethal_slope_deg=lethal_slope_deg, every_cells=args.roses)
            except ValueError as exc:
                return fail(PROG, f"--roses: {exc}", EXIT_USAGE)
        else:
            decor = render.Decor(scale=args.scale, title=title, legend=True, vehicle_rc=vehicle_rc,
                                 vehicle_yaw_rad=yaw, resolution_m=r)
            if drawn_as == "map":
                image = render.render_map(layers, decor, lethal_slope_deg=lethal_slope_deg)
            else:
                name = "cost" if drawn_as == "cost" else next(iter(layers))
                image = render.render_layer(name, layers[name], decor)
        try:
            render.write_png(args.out, image)
        except OSError as exc:
            return fail(PROG, f"--out: {exc}", EXIT_FAILURE)
        print(f"wrote {args.out}")
    return 0
