"""What a map says once nobody has updated it for a while."""

from __future__ import annotations

import dataclasses

import numpy as np

from slopemap.core.layers import COST, HEADINGS_BLOCKED, LETHAL, SPEED_LIMIT, unknown_value
from slopemap.core.snapshot import MapSnapshot

#: Layers that a stale map publishes and returns as unknown: what a planner acts on.
STALE_UNKNOWN_LAYERS = (COST, LETHAL, HEADINGS_BLOCKED, SPEED_LIMIT)


def stale_view(snapshot: MapSnapshot) -> MapSnapshot:
    """``snapshot`` with :data:`STALE_UNKNOWN_LAYERS` all unknown (cost -1, lethal 255, every heading
    blocked, speed limit NaN).

    A map nobody has updated for a while must not keep telling a planner that cells are free;
    the slope layers stay, for display and diagnosis.
    """
    layers = dict(snapshot.layers)
    for name in STALE_UNKNOWN_LAYERS:
        if name in layers:
            unknown = np.full(layers[name].shape, unknown_value(name), dtype=layers[name].dtype)
            unknown.flags.writeable = False
            layers[name] = unknown
    return dataclasses.replace(snapshot, layers=layers)
