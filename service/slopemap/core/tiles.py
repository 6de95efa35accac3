"""World-anchored tiles of a snapshot's layers.

Tile ``(tx, ty)`` of side ``T`` cells covers lattice cells ``ix in [tx*T, (tx+1)*T)``,
``iy in [ty*T, (ty+1)*T)``; ``tx = floor(ix / T)``. Tile keys therefore do not move when the
window does. Cells of a tile outside the window hold the layer's unknown value.
"""

from __future__ import annotations

import numpy as np

from slopemap.core.layers import unknown_value
from slopemap.core.snapshot import MapSnapshot


def tile_indices(origin_ix: int, origin_iy: int, shape: tuple[int, int], tile_size: int) -> list[tuple[int, int]]:
    """Every ``(tx, ty)`` that overlaps the window, row-major from the min corner."""
    rows, cols = shape
    tx0, tx1 = origin_ix // tile_size, (origin_ix + cols - 1) // tile_size
    ty0, ty1 = origin_iy // tile_size, (origin_iy + rows - 1) // tile_size
    return [(tx, ty) for ty in range(ty0, ty1 + 1) for tx in range(tx0, tx1 + 1)]


def extract_tile(snapshot: MapSnapshot, layer: str, tx: int, ty: int, tile_size: int) -> np.ndarray:
    """Layer ``layer`` over tile ``(tx, ty)``: a new ``(tile_size, tile_size)`` array of the layer's dtype."""
    src = snapshot.layers[layer]
    out = np.full((tile_size, tile_size), unknown_value(layer), dtype=src.dtype)
    rows, cols = src.shape
    # Tile's lattice span relative to the window, clipped to the window.
    c0, r0 = tx * tile_size - snapshot.origin_ix, ty * tile_size - snapshot.origin_iy
    cs, ce = max(c0, 0), min(c0 + tile_size, cols)
    rs, re = max(r0, 0), min(r0 + tile_size, rows)
    if cs < ce and rs < re:
        out[rs - r0 : re - r0, cs - c0 : ce - c0] = src[rs:re, cs:ce]
    return out
