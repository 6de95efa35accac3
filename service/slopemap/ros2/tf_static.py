"""Sensor extrinsics from ``/tf_static``: the static frames below the vehicle frame, composed."""

from __future__ import annotations

import math
import threading

from slopemap import wire
from slopemap.core.pose import Pose, compose
from slopemap.wire.cdr import deserialize

TF_MESSAGE = "tf2_msgs/msg/TFMessage"
TF_STATIC_TOPIC = "/tf_static"


def _frame(name: str) -> str:
    return name[1:] if name.startswith("/") else name  # tf2 frame ids carry no leading slash


class StaticTree:
    """The static transforms heard so far (child -> parent and its pose), thread-safe."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._parents: dict[str, tuple[str, Pose]] = {}

    def add(self, payload: bytes) -> int:
        """Add one CDR TFMessage; the number of transforms in it. Raises :class:`wire.WireError`."""
        msg = deserialize(payload, TF_MESSAGE)
        edges = []
        for ts in msg.transforms:
            t, q = ts.transform.translation, ts.transform.rotation
            quat = (float(q.x), float(q.y), float(q.z), float(q.w))
            norm = math.sqrt(sum(c * c for c in quat))
            if not (math.isfinite(norm) and norm > 0) or not all(math.isfinite(float(v)) for v in (t.x, t.y, t.z)):
                raise wire.WireError("bad_field", f"transform {ts.child_frame_id!r} is not finite", field="transforms")
            pose = Pose(0, (float(t.x), float(t.y), float(t.z)), tuple(c / norm for c in quat))  # type: ignore[arg-type]
            edges.append((_frame(ts.child_frame_id), _frame(ts.header.frame_id), pose))
        with self._lock:
            for child, parent, pose in edges:
                self._parents[child] = (parent, pose)
        return len(edges)

    def extrinsics(self, vehicle_frame: str) -> dict[str, Pose]:
        """Each frame that hangs below ``vehicle_frame`` by static transforms -> its pose in it."""
        with self._lock:
            parents = dict(self._parents)
        out = {}
        for frame in parents:
            chain, seen, at = [], {frame}, frame
            while at != vehicle_frame and at in parents:
                parent, pose = parents[at]
                chain.append(pose)
                if parent in seen:
                    break
                seen.add(parent)
                at = parent
            if at == vehicle_frame and chain and frame != vehicle_frame:
                pose = chain[-1]
                for inner in reversed(chain[:-1]):
                    pose = compose(pose, inner)
                out[frame] = pose
        return out
