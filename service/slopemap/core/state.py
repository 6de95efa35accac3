"""The fused map carried from one cloud to the next, and its window moves.

:class:`FusedState` holds the fused arrays at one window origin, never written in place: each
update makes a new state, which the snapshot of that update may share. When the vehicle moves,
:meth:`FusedState.moved_to` shifts the window (retained cells exact, entering cells unknown).
"""

from __future__ import annotations

import dataclasses
import types

import numpy as np

from slopemap.core import grid


@dataclasses.dataclass(frozen=True)
class FusedState:
    """The fused map at one window origin: named ``(H, W)`` arrays, never written in place.

    Float arrays (NaN where unknown) and bool ``*_known`` masks. Which arrays exist depends on
    :attr:`FusionParams.slope_fusion`: ``grad_x, grad_y, grad_var, grad_known`` (vector) or
    ``slope, slope_var, slope_known, slope_dir, slope_dir_var, dir_known`` (paper); always
    ``roughness, roughness_var, roughness_known``.
    """

    origin_ix: int
    origin_iy: int
    arrays: types.MappingProxyType

    VECTOR = ("grad_x", "grad_y", "grad_var", "grad_known")
    PAPER = ("slope", "slope_var", "slope_known", "slope_dir", "slope_dir_var", "dir_known")
    ROUGHNESS = ("roughness", "roughness_var", "roughness_known")

    @classmethod
    def empty(cls, origin_ix: int, origin_iy: int, cells: int, slope_fusion: str) -> FusedState:
        names = (cls.VECTOR if slope_fusion == "vector" else cls.PAPER) + cls.ROUGHNESS
        nan = np.full((cells, cells), np.nan, np.float32)
        no = np.zeros((cells, cells), bool)
        return cls(origin_ix, origin_iy,
                   types.MappingProxyType({k: no if k.endswith("_known") else nan for k in names}))

    def __getitem__(self, name: str) -> np.ndarray:
        return self.arrays[name]

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for a in self.arrays.values())

    def replaced(self, **arrays: np.ndarray) -> FusedState:
        return FusedState(self.origin_ix, self.origin_iy, types.MappingProxyType({**self.arrays, **arrays}))

    def forgotten(self, mask: np.ndarray) -> FusedState:
        """The state with the fused ground (slope and roughness) unknown on ``mask`` (bool
        ``(H, W)``); other arrays (the obstacles') as they are."""
        if not mask.any():
            return self
        ground = set(self.VECTOR + self.PAPER + self.ROUGHNESS)
        return self.replaced(**{k: np.where(mask, False if a.dtype == bool else np.nan, a).astype(a.dtype)
                                for k, a in self.arrays.items() if k in ground})

    def moved_to(self, origin_ix: int, origin_iy: int) -> FusedState:
        """The state with the window at a new origin: retained cells exact, entering cells unknown."""
        dx, dy = origin_ix - self.origin_ix, origin_iy - self.origin_iy
        if dx == 0 and dy == 0:
            return self
        moved = {k: grid.shift_window(a, dx, dy, False if a.dtype == bool else np.nan)
                 for k, a in self.arrays.items()}
        return FusedState(origin_ix, origin_iy, types.MappingProxyType(moved))
