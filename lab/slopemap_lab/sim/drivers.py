"""sensor_msgs/PointCloud2 as real LiDAR drivers lay it out, ROS 2 CDR.

Three layouts, after the drivers' default point types:

- ``ouster``: x, y, z FLOAT32, 4 bytes padding, intensity FLOAT32, t UINT32 (ns after the stamp),
  reflectivity UINT16, ring UINT16, ambient UINT16, range UINT32 (mm); point_step 48;
  organized (height = rings, width = azimuths), row 0 the top beam; no-returns (0, 0, 0) with
  range 0; is_dense false.
- ``velodyne``: x, y, z, intensity FLOAT32, ring UINT16, time FLOAT32 (s after the stamp),
  packed, point_step 22; unorganized (height 1, no-returns dropped, is_dense true) or, as
  ``velodyne_organized``, height = rings with NaN no-returns (is_dense false).
- ``hesai``: x, y, z, intensity FLOAT32, ring UINT16, timestamp FLOAT64 (absolute, s), packed,
  point_step 26; unorganized.

Every cloud is in the sensor frame, stamped at the start of its sweep (as Ouster and Velodyne
stamp). The points come from :class:`~slopemap_lab.sim.organized.OrganizedScan`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from slopemap.wire import cdr
from slopemap_lab.sim.organized import OrganizedScan

INT8, UINT8, INT16, UINT16, INT32, UINT32, FLOAT32, FLOAT64 = range(1, 9)
_FORMATS = {UINT16: "<u2", UINT32: "<u4", FLOAT32: "<f4", FLOAT64: "<f8"}


@dataclasses.dataclass(frozen=True)
class DriverLayout:
    """A driver's PointCloud2 layout.

    Attributes:
        name: the layout's name (:data:`LAYOUTS`).
        fields: ``(name, offset, datatype)`` of each PointField (datatype as in sensor_msgs/PointField).
        point_step: bytes per point.
        organized: height = rings, width = azimuths (else height 1, returns only).
        no_return: how an organized cloud marks a ray without return: ``"zero"`` or ``"nan"``.
        top_first: row 0 (and ring 0) is the top beam, as Ouster lays it out.
        frame_id, topic: the driver's usual sensor frame and topic.
    """

    name: str
    fields: tuple[tuple[str, int, int], ...]
    point_step: int
    organized: bool
    no_return: str = "nan"
    top_first: bool = False
    frame_id: str = "lidar"
    topic: str = "/points"


_VELODYNE_FIELDS = (("x", 0, FLOAT32), ("y", 4, FLOAT32), ("z", 8, FLOAT32), ("intensity", 12, FLOAT32),
                    ("ring", 16, UINT16), ("time", 18, FLOAT32))

OUSTER = DriverLayout("ouster", (("x", 0, FLOAT32), ("y", 4, FLOAT32), ("z", 8, FLOAT32),
                                 ("intensity", 16, FLOAT32), ("t", 20, UINT32), ("reflectivity", 24, UINT16),
                                 ("ring", 26, UINT16), ("ambient", 28, UINT16), ("range", 32, UINT32)),
                      48, organized=True, no_return="zero", top_first=True, frame_id="os_sensor",
                      topic="/ouster/points")
VELODYNE = DriverLayout("velodyne", _VELODYNE_FIELDS, 22, organized=False, frame_id="velodyne",
                        topic="/velodyne_points")
VELODYNE_ORGANIZED = dataclasses.replace(VELODYNE, name="velodyne_organized", organized=True, no_return="nan")
HESAI = DriverLayout("hesai", (("x", 0, FLOAT32), ("y", 4, FLOAT32), ("z", 8, FLOAT32), ("intensity", 12, FLOAT32),
                               ("ring", 16, UINT16), ("timestamp", 18, FLOAT64)),
                     26, organized=False, frame_id="hesai_lidar", topic="/lidar_points")

#: Layout name -> layout.
LAYOUTS: dict[str, DriverLayout] = {d.name: d for d in (OUSTER, VELODYNE, VELODYNE_ORGANIZED, HESAI)}


def get_layout(layout: str | DriverLayout) -> DriverLayout:
    """``layout`` itself, or the one registered under that name; ``ValueError`` naming the choices."""
    if isinstance(layout, DriverLayout):
        return layout
    try:
        return LAYOUTS[layout]
    except KeyError:
        raise ValueError(f"unknown driver layout {layout!r}; choose one of {', '.join(LAYOUTS)}") from None


def driver_points(cloud: OrganizedScan, layout: str | DriverLayout) -> np.ndarray:
    """The cloud's points as the layout's structured array (itemsize ``point_step``, little-endian):
    ``(rings, azimuths)`` when organized, else ``(1, returns)``."""
    lay = get_layout(layout)
    dtype = np.dtype({"names": [f[0] for f in lay.fields], "formats": [_FORMATS[f[2]] for f in lay.fields],
                      "offsets": [f[1] for f in lay.fields], "itemsize": lay.point_step})
    rows = np.arange(cloud.shape[0])[::-1] if lay.top_first else np.arange(cloud.shape[0])
    valid = cloud.valid[rows]
    xyz = cloud.xyz[rows].copy()
    xyz[~valid] = 0.0 if lay.no_return == "zero" else np.nan
    ring = np.broadcast_to(np.arange(len(rows), dtype=np.uint16)[:, None], valid.shape) if lay.top_first \
        else cloud.ring[rows]
    t_ns = cloud.time_offset_ns[rows]
    values = {
        "x": xyz[..., 0], "y": xyz[..., 1], "z": xyz[..., 2],
        "intensity": cloud.intensity[rows],
        "t": t_ns,
        "reflectivity": np.rint(cloud.intensity[rows]).astype(np.uint16),
        "ring": ring,
        "ambient": np.where(valid, 30, 0).astype(np.uint16),
        "range": np.rint(np.minimum(cloud.range_m[rows].astype(np.float64) * 1e3, 2**32 - 1)).astype(np.uint32),
        "time": (t_ns * 1e-9).astype(np.float32),
        "timestamp": (cloud.stamp_ns + t_ns.astype(np.int64)) * 1e-9,
    }
    points = np.zeros(valid.shape, dtype=dtype)  # the padding bytes stay zero
    for name in dtype.names:
        points[name] = values[name]
    return points if lay.organized else points[valid][None, :]


def encode_driver_cloud_cdr(cloud: OrganizedScan, layout: str | DriverLayout, frame_id: str | None = None) -> bytes:
    """sensor_msgs/PointCloud2 (little-endian CDR) of ``cloud`` in ``layout``, stamped
    ``cloud.stamp_ns``, in ``frame_id`` (default: the layout's)."""
    lay = get_layout(layout)
    points = driver_points(cloud, lay)
    height, width = points.shape
    t = cdr.TYPESTORE.types
    pf = t["sensor_msgs/msg/PointField"]
    dense = not lay.organized or bool(cloud.valid.all())
    msg = t[cdr.POINTCLOUD2](
        header=cdr.header_cdr(cloud.stamp_ns, frame_id or lay.frame_id), height=height, width=width,
        fields=[pf(name=n, offset=o, datatype=d, count=1) for n, o, d in lay.fields],
        is_bigendian=False, point_step=lay.point_step, row_step=lay.point_step * width,
        data=np.frombuffer(points.tobytes(), dtype=np.uint8), is_dense=dense)
    return cdr.serialize(msg, cdr.POINTCLOUD2)
