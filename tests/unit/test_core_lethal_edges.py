"""Lethal edges against unseen ground: the front flank of a berm whose top the sensor cannot see
is narrower than the vehicle-size kernel, and the paper's opening erases it; counting the unseen
cells as lethal in the opening keeps it, and keeps it off the unseen cells."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from slopemap.core.mapper import SlopeMapper
from slopemap.core.params import CoreParams
from slopemap.core.pose import Pose


def _flank_map(open_unknown_as_lethal: bool):
    """A 30 deg flank from x = 0 to 1.45 m, flat ground before it, nothing seen beyond it."""
    tan = math.tan(math.radians(30.0))
    x, y = np.meshgrid(np.arange(-10.0, 1.45, 0.05), np.arange(-6.0, 6.0, 0.05))
    z = np.where(x < 0.0, 0.0, tan * x)
    xyz = np.column_stack([x.ravel(), y.ravel(), z.ravel()]).astype(np.float32)
    p = CoreParams()
    p = dataclasses.replace(p, lethal=dataclasses.replace(p.lethal, vegetation_filter=False,
                                                          open_unknown_as_lethal=open_unknown_as_lethal))
    snap = SlopeMapper(p).update(xyz, None, Pose(0, (-5.0, 0.0, 0.0)))
    r = snap.resolution_m
    cx = snap.origin_m[0] + (np.arange(snap.shape[1]) + 0.5) * r
    cy = snap.origin_m[1] + (np.arange(snap.shape[0]) + 0.5) * r
    known = np.isfinite(snap.layers["slope"])
    flank = ((cx > 0.15) & (cx < 1.35))[None, :] & (np.abs(cy) < 5.0)[:, None] & known
    return snap, flank, known


def test_a_flank_whose_top_is_unseen_is_lethal_with_unknown_counted_as_lethal_in_the_opening():
    snap, flank, known = _flank_map(True)
    lethal = snap.layers["lethal"]
    assert flank.sum() > 40
    assert np.degrees(snap.layers["slope"][flank]).min() == pytest.approx(30.0, abs=3.0)
    assert (lethal[flank] == 1).mean() >= 0.97
    assert np.all(lethal[~known] == 255)  # unseen cells stay unknown, never lethal or free


def test_the_papers_opening_erases_that_flank():
    snap, flank, _ = _flank_map(False)
    assert (snap.layers["lethal"][flank] == 1).mean() < 0.5
