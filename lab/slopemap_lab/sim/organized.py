"""Organized clouds: a revolution as a real driver lays it out, ``(rings, azimuths)`` in firing order.

Row ``r`` is ring ``r`` (0 = lowest elevation), column ``k`` the k-th firing (azimuth
``k * 360 / n`` deg counter-clockwise from forward). Points are in the sensor frame at their
firing instant, as drivers publish them. A ray with no return (nothing in range, lost, dropped)
keeps its slot: NaN (Velodyne and Ouster drivers publishing ``is_dense = false``) or (0, 0, 0)
(Ouster's default), with range and intensity 0; its time and ring are still set, as a driver sets
them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator
from typing import NamedTuple

import numpy as np

from slopemap.core.pose import Pose
from slopemap_lab.sim.drive import Drive
from slopemap_lab.sim.lidar import LidarOptions, Scan, scan
from slopemap_lab.sim.objects import truth_labels
from slopemap_lab.sim.scenes import Scene

#: How a ray without a return is written: NaN in x, y, z, or all three 0.
NO_RETURN = ("nan", "zero")
#: :attr:`OrganizedScan.kind` of a slot without a return (others: ``lidar.SURFACE``, ``CROWN``, ``WILD``).
NONE_KIND = 255


@dataclasses.dataclass(frozen=True)
class OrganizedScan:
    """One revolution, organized. Every array is ``(rings, azimuths)`` (``xyz``: ``(rings, azimuths, 3)``).

    Attributes:
        stamp_ns: the cloud's stamp, the start of the sweep, ns.
        xyz: float32, sensor frame at the firing instant, m; NaN or 0 where ``~valid``.
        valid: bool, the ray returned.
        range_m: float32, m, 0 where ``~valid``.
        intensity: float32 in [0, 255], 0 where ``~valid``.
        time_offset_ns: uint32, firing time after ``stamp_ns``, ns (every slot, returned or not).
        ring: uint16, the row's ring index (0 = lowest).
        kind: uint8, ``lidar.SURFACE`` / ``CROWN`` / ``WILD``, :data:`NONE_KIND` where ``~valid``.
        is_ground: bool, the truth label (False where ``~valid``).
        xyz_map: float32, the true map-frame point (NaN where ``~valid``), m.
        no_return: ``"nan"`` or ``"zero"``: how ``xyz`` marks a missing return.
    """

    stamp_ns: int
    xyz: np.ndarray
    valid: np.ndarray
    range_m: np.ndarray
    intensity: np.ndarray
    time_offset_ns: np.ndarray
    ring: np.ndarray
    kind: np.ndarray
    is_ground: np.ndarray
    xyz_map: np.ndarray
    no_return: str = "nan"

    @property
    def shape(self) -> tuple[int, int]:
        """``(rings, azimuths)``."""
        return self.valid.shape  # type: ignore[return-value]


def organize(s: Scan, options: LidarOptions, stamp_ns: int, is_ground: np.ndarray, *,
             no_return: str = "nan") -> OrganizedScan:
    """Lay ``s`` (a :func:`~slopemap_lab.sim.lidar.scan` made with ``options``) out as
    ``(rings, azimuths)``, with its truth labels ``is_ground`` (bool ``(N,)``)."""
    if no_return not in NO_RETURN:
        raise ValueError(f"no_return must be 'nan' or 'zero', got {no_return!r}")
    rings, n_az = options.rings, len(options.azimuths_rad)
    r, c = s.ring.astype(np.intp), s.column.astype(np.intp)
    fill = np.nan if no_return == "nan" else 0.0
    xyz = np.full((rings, n_az, 3), fill, dtype=np.float32)
    xyz[r, c] = s.xyz_sensor
    valid = np.zeros((rings, n_az), dtype=bool)
    valid[r, c] = True
    range_m = np.zeros((rings, n_az), dtype=np.float32)
    range_m[r, c] = s.range_m
    intensity = np.zeros((rings, n_az), dtype=np.float32)
    intensity[r, c] = s.intensity
    kind = np.full((rings, n_az), NONE_KIND, dtype=np.uint8)
    kind[r, c] = s.kind
    ground = np.zeros((rings, n_az), dtype=bool)
    ground[r, c] = is_ground
    xyz_map = np.full((rings, n_az, 3), np.nan, dtype=np.float32)
    xyz_map[r, c] = s.xyz
    col_time = np.rint(np.arange(n_az) / n_az * options.sweep_s * 1e9).astype(np.uint32)
    return OrganizedScan(int(stamp_ns), xyz, valid, range_m, intensity,
                         np.broadcast_to(col_time, (rings, n_az)).copy(),
                         np.broadcast_to(np.arange(rings, dtype=np.uint16)[:, None], (rings, n_az)).copy(),
                         kind, ground, xyz_map, no_return)


def organized_scan(scene: Scene, vehicle: Pose, options: LidarOptions = LidarOptions(),
                   rng: np.random.Generator | None = None, *, pose_at: Callable[[int], Pose] | None = None,
                   wild: bool | None = None, no_return: str = "nan") -> OrganizedScan:
    """:func:`~slopemap_lab.sim.lidar.scan` (same arguments) laid out as ``(rings, azimuths)``
    (:func:`organize`), stamped ``vehicle.stamp_ns``, with its truth labels."""
    s = scan(scene, vehicle, options, rng, pose_at=pose_at, wild=wild)
    return organize(s, options, vehicle.stamp_ns, truth_labels(scene, s.xyz, s.kind), no_return=no_return)


class OrganizedFrame(NamedTuple):
    """One revolution of a drive, organized: ``stamp_ns``, the reported ``pose`` and the
    ``true_pose`` at the stamp, and the ``cloud``."""

    stamp_ns: int
    pose: Pose
    true_pose: Pose
    cloud: OrganizedScan


def organized_frames(drive: Drive, seconds: float | None = None, *, no_return: str = "nan") -> Iterator[OrganizedFrame]:
    """The drive's clouds (:meth:`Drive.scans`: the same casts as its frames), organized."""
    for stamp, s in drive.scans(seconds):
        cloud = organize(s, drive.lidar, stamp, truth_labels(drive.scene, s.xyz, s.kind), no_return=no_return)
        yield OrganizedFrame(stamp, drive.reported_pose(stamp), drive.true_pose(stamp), cloud)
