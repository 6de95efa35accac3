"""Wire benchmarks: decoding a 100k-point cloud (msgpack, CDR) and encoding every tile of an update.

Each figure has a same-run baseline doing the irreducible work on the same bytes (a copy of the
point data, a bare ``msgpack.unpackb``, a ``tobytes`` of every layer), so the ratios say how much
the codec adds on this machine.
"""

from __future__ import annotations

import msgpack
import numpy as np

from slopemap_lab.bench.common import Result, timed
from slopemap.core.layers import ALL, CONTRACT, DTYPE
from slopemap.core.params import GridParams
from slopemap.core.pose import Pose
from slopemap.core.snapshot import MapSnapshot
from slopemap.wire import (
    decode_cloud,
    encode_cloud_cdr,
    encode_cloud_msgpack,
    encode_grid_map_cdr,
    encode_grid_map_msgpack,
    encode_occupancy_grid_cdr,
    encode_tiles_msgpack,
)

N_POINTS = 100_000
CELLS = 167
TILE_SIZE = GridParams().tile_size  # the service's default


def _snapshot(cells: int) -> MapSnapshot:
    rng = np.random.default_rng(0)
    layers = {}
    for name in ALL:
        dt = DTYPE[name]
        a = rng.random((cells, cells), dtype=np.float32) if dt == np.float32 else rng.integers(0, 2, (cells, cells))
        a = np.asarray(a, dtype=dt)
        a.flags.writeable = False
        layers[name] = a
    half = cells // 2
    return MapSnapshot(1, 1_700_000_000_000_000_000, 0.3, -half, -half, Pose(0, (0.0, 0.0, 0.0)), layers)


def run(*, quick: bool) -> list[Result]:
    repeats = 20 if quick else 200
    rng = np.random.default_rng(1)
    xyz = rng.normal(scale=20.0, size=(N_POINTS, 3)).astype(np.float32)
    rough = rng.random(N_POINTS, dtype=np.float32)
    mp_payload = encode_cloud_msgpack(xyz, rough, 1_700_000_000_000_000_000, "lidar")
    cdr_payload = encode_cloud_cdr(xyz, rough, 1_700_000_000_000_000_000, "lidar")
    points = f"{N_POINTS // 1000}k pts"
    results = []

    copy = timed(f"baseline.frombuffer_copy[{points}, 16 B/pt]",
                 lambda: np.frombuffer(cdr_payload, dtype=np.uint8).copy(), repeats=repeats)
    unpack = timed(f"baseline.msgpack_unpackb[{points}]",
                   lambda: msgpack.unpackb(mp_payload, raw=False), repeats=repeats)
    results += [copy, unpack]
    mp = timed(f"wire.decode_cloud.msgpack[{points}]", lambda: decode_cloud(mp_payload), repeats=repeats,
               target="<= 0.3 ms", baseline=copy, bytes=len(mp_payload))
    cdr = timed(f"wire.decode_cloud.cdr[{points}]", lambda: decode_cloud(cdr_payload), repeats=repeats,
                target="<= 0.3 ms", baseline=copy, bytes=len(cdr_payload))
    results += [mp, cdr]
    results.append(timed(f"wire.decode_cloud.msgpack[{points}] vs unpackb", lambda: decode_cloud(mp_payload),
                         repeats=repeats, baseline=unpack))

    snap = _snapshot(CELLS)
    n_tiles = len(encode_tiles_msgpack(snap, ALL, TILE_SIZE, "map"))
    size = f"{CELLS}x{CELLS}"
    layer_bytes = timed(f"baseline.tobytes[{len(ALL)} layers, {size}]",
                        lambda: [a.tobytes() for a in snap.layers.values()], repeats=repeats)
    results.append(layer_bytes)
    results.append(timed(f"wire.encode_tiles_msgpack[{size}, {len(ALL)} layers, T={TILE_SIZE}]",
                         lambda: encode_tiles_msgpack(snap, ALL, TILE_SIZE, "map"), repeats=repeats,
                         target="<= 1 ms", baseline=layer_bytes, tiles=n_tiles))
    results.append(timed(f"wire.encode_grid_map_msgpack[{size}, {len(ALL)} layers]",
                         lambda: encode_grid_map_msgpack(snap, None, "map"), repeats=repeats, baseline=layer_bytes))
    results.append(timed(f"wire.encode_occupancy_grid_cdr[{size}]",
                         lambda: encode_occupancy_grid_cdr(snap, "map"), repeats=repeats))
    results.append(timed(f"wire.encode_grid_map_cdr[{size}, {len(CONTRACT)} layers]",
                         lambda: encode_grid_map_cdr(snap, CONTRACT, "map"), repeats=repeats))
    return results
