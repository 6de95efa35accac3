"""The transforms of a bag: the static chain from a sensor to the vehicle, and vehicle poses from /tf."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence
from typing import Any

from slopemap.bag.errors import BagError
from slopemap.bag.payloads import deserialize
from slopemap.core.pose import Pose, compose

TF_MESSAGE = "tf2_msgs/msg/TFMessage"
TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"


def _pose_of_transform(stamp_ns: int, t: Any) -> Pose:
    tr, q = t.translation, t.rotation
    quat = (float(q.x), float(q.y), float(q.z), float(q.w))
    norm = math.sqrt(sum(c * c for c in quat))
    if not (math.isfinite(norm) and norm > 0):
        raise BagError(f"a transform has a bad rotation {quat}")
    if abs(norm - 1.0) > 1e-9:  # leave rounding-level deviations alone, as the wire decoders do
        quat = tuple(c / norm for c in quat)  # type: ignore[assignment]
    return Pose(stamp_ns, (float(tr.x), float(tr.y), float(tr.z)), quat)  # type: ignore[arg-type]


def strip_frame(frame: str) -> str:
    return frame[1:] if frame.startswith("/") else frame  # tf2 frame ids have no leading slash


@dataclasses.dataclass
class TfTree:
    """The frame tree of a bag: child -> (parent, static transform or None for a moving edge)."""

    parents: dict[str, tuple[str, Pose | None]] = dataclasses.field(default_factory=dict)

    def add_tf_message(self, raw: bytes, topic: str, *, static: bool) -> list[tuple[str, str, Pose]]:
        """Add the transforms of one TFMessage; ``(parent, child, transform)`` of each."""
        msg = deserialize(raw, TF_MESSAGE, topic)
        out = []
        for ts in msg.transforms:
            parent, child = strip_frame(ts.header.frame_id), strip_frame(ts.child_frame_id)
            stamp = int(ts.header.stamp.sec) * 1_000_000_000 + int(ts.header.stamp.nanosec)
            pose = _pose_of_transform(stamp, ts.transform)
            if static or child not in self.parents or self.parents[child][1] is None:
                self.parents[child] = (parent, pose if static else None)
            out.append((parent, child, pose))
        return out

    def moving_edges(self) -> list[tuple[str, str]]:
        return sorted((p, c) for c, (p, t) in self.parents.items() if t is None)

    def chain(self, parent: str, child: str) -> list[tuple[str, str, Pose | None]] | None:
        """Edges ``(parent, child, static transform or None)`` from ``parent`` down to ``child``."""
        edges = []
        frame = child
        seen = {frame}
        while frame != parent:
            if frame not in self.parents:
                return None
            up, t = self.parents[frame]
            edges.append((up, frame, t))
            if up in seen:
                return None
            seen.add(up)
            frame = up
        return edges[::-1]

    def static_extrinsics(self, vehicle_frame: str, exclude: Iterable[str] = ()) -> dict[str, Pose]:
        """Each frame hanging below ``vehicle_frame`` by static transforms only -> its pose in it."""
        out = {}
        skip = set(exclude) | {vehicle_frame}
        for frame in self.parents:
            if frame in skip:
                continue
            edges = self.chain(vehicle_frame, frame)
            if edges and all(t is not None for _, _, t in edges):
                out[frame] = compose_chain([t for _, _, t in edges])  # type: ignore[misc]
        return out


def compose_chain(transforms: Sequence[Pose]) -> Pose:
    out = transforms[0]
    for t in transforms[1:]:
        out = compose(out, t)
    return out


class TfPoser:
    """Vehicle poses ``parent -> child`` from a ``/tf`` chain with exactly one moving edge
    (static edges above and below it are composed in)."""

    def __init__(self, tree: TfTree, parent: str, child: str) -> None:
        edges = tree.chain(parent, child)
        if edges is None:
            frames = ", ".join(f"{p}->{c}" for c, (p, _) in sorted(tree.parents.items())) or "none"
            raise BagError(f"no transform chain from {parent!r} to {child!r} in /tf and /tf_static "
                           f"(edges: {frames})")
        moving = [i for i, (_, _, t) in enumerate(edges) if t is None]
        if len(moving) != 1:
            what = "only static transforms" if not moving else \
                f"{len(moving)} moving transforms ({', '.join(f'{edges[i][0]}->{edges[i][1]}' for i in moving)})"
            raise BagError(f"the chain {parent!r} -> {child!r} has {what}; replay needs exactly one moving "
                           f"transform (pick it with --tf PARENT CHILD)")
        i = moving[0]
        self.parent, self.child = parent, child
        self.edge = (edges[i][0], edges[i][1])
        self.above = [t for _, _, t in edges[:i]]
        self.below = [t for _, _, t in edges[i + 1:]]

    def poses(self, transforms: Iterable[tuple[str, str, Pose]]) -> list[Pose]:
        """The vehicle poses carried by one TFMessage's transforms."""
        out = []
        for parent, child, t in transforms:
            if (parent, child) != self.edge:
                continue
            pose = compose_chain([*self.above, t, *self.below])
            out.append(dataclasses.replace(pose, stamp_ns=t.stamp_ns))
        return out
