"""ROS 2 CDR codecs (rosbags, no ROS install).

In: sensor_msgs/PointCloud2, geometry_msgs/PoseStamped, nav_msgs/Odometry.
Out: nav_msgs/OccupancyGrid of the ``cost`` layer and grid_map_msgs/GridMap (ROS 2 definition).

Every payload starts with the 4-byte CDR encapsulation header: ``00 01 00 00`` little-endian,
``00 00 00 00`` big-endian (rosbags writes and checks it). The options bytes may carry up to
3 bytes of trailing alignment padding, which are accepted.

grid_map_msgs/GridMap as emitted here (see ``schemas/README.md``): one Float32MultiArray per layer,
column-major storage of grid_map's matrix, whose row index runs along -x and column index along
-y from the cell at the max-x, max-y corner. For our ``A[row=y, col=x]`` (row 0 at min y) that
storage is exactly ``A[::-1, ::-1]`` flattened in C order; ``layout.dim`` =
``[("column_index", rows, rows*cols), ("row_index", cols, cols)]``; ``info.pose`` is the window
centre; uint8 and int8 layers are sent as float32 with their unknown value (255, -1) as NaN.
"""

from __future__ import annotations

import math
import struct
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from slopemap.core.layers import COST, SLOPE, is_known
from slopemap.core.pose import Pose
from slopemap.core.snapshot import MapSnapshot
from slopemap.wire.errors import DEFAULT_LIMITS, DecodeLimits, WireError
from slopemap.wire.messages import INT32_MAX, NSEC_PER_SEC
from slopemap.wire.pointcloud import PointLayout, pack_points, read_points

POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
ODOMETRY = "nav_msgs/msg/Odometry"
OCCUPANCY_GRID = "nav_msgs/msg/OccupancyGrid"
GRID_MAP = "grid_map_msgs/msg/GridMap"
GRID_MAP_INFO = "grid_map_msgs/msg/GridMapInfo"
COSTMAP_FILTER_INFO = "nav2_msgs/msg/CostmapFilterInfo"

# ROS 2 branch of ANYbotics/grid_map, grid_map_msgs/msg/*.msg (comments dropped).
GRID_MAP_INFO_MSG = """\
float64 resolution
float64 length_x
float64 length_y
geometry_msgs/Pose pose
"""
GRID_MAP_MSG = """\
std_msgs/Header header
grid_map_msgs/GridMapInfo info
string[] layers
string[] basic_layers
std_msgs/Float32MultiArray[] data
uint16 outer_start_index
uint16 inner_start_index
"""

# ros-navigation/navigation2, nav2_msgs/msg/CostmapFilterInfo.msg (comments dropped).
COSTMAP_FILTER_INFO_MSG = """\
std_msgs/Header header
uint8 type
string filter_mask_topic
float32 base
float32 multiplier
"""

#: Header of a little-endian CDR payload.
CDR_LE = b"\x00\x01\x00\x00"
CDR_BE = b"\x00\x00\x00\x00"



def cdr_stamp_ns(raw: bytes | memoryview) -> int | None:
    """The ``header.stamp`` of a CDR message whose first field is a std_msgs/Header, read in place
    (the stamp sits at a fixed offset after the encapsulation header), ns; None when it is not one."""
    head = bytes(raw[:12])
    if len(head) < 12 or head[0] != 0 or head[1] not in (0, 1):
        return None
    sec, nanosec = struct.unpack("<iI" if head[1] == 1 else ">iI", head[4:12])
    return sec * NSEC_PER_SEC + nanosec

def _make_typestore() -> Any:
    store = get_typestore(Stores.ROS2_HUMBLE)
    types = {}
    types.update(get_types_from_msg(GRID_MAP_INFO_MSG, GRID_MAP_INFO))
    types.update(get_types_from_msg(GRID_MAP_MSG, GRID_MAP))
    types.update(get_types_from_msg(COSTMAP_FILTER_INFO_MSG, COSTMAP_FILTER_INFO))
    store.register(types)
    return store


TYPESTORE = _make_typestore()
_T = TYPESTORE.types


def deserialize(payload: bytes | memoryview, typename: str) -> Any:
    """rosbags' deserialiser, with every failure raised as :class:`WireError`. A ``bytes`` payload
    goes in as a memoryview: rosbags slices off the encapsulation header, which copies bytes (a
    cloud's whole data) and not a view; the arrays it returns are read-only views either way, of
    an object nothing can change."""
    if isinstance(payload, bytes):
        payload = memoryview(payload)
    try:
        return TYPESTORE.deserialize_cdr(payload, typename)
    except Exception as exc:  # rosbags raises SerdeError, but also IndexError/struct.error on junk
        text = str(exc)
        short = type(exc).__name__ in ("error", "IndexError") or "length" in text or "buffer" in text \
            or "size mismatch" in text
        reason = "truncated" if short and "size mismatch" not in text else "bad_cdr"
        raise WireError(reason, f"{typename}: {text or type(exc).__name__}") from None


def serialize(message: Any, typename: str, *, little_endian: bool = True) -> bytes:
    return bytes(TYPESTORE.serialize_cdr(message, typename, little_endian=little_endian))


# ---------------------------------------------------------------------------------------------
# Small builders


def _time(stamp_ns: int) -> Any:
    sec, nanosec = divmod(int(stamp_ns), NSEC_PER_SEC)
    return _T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)


def header_cdr(stamp_ns: int, frame_id: str) -> Any:
    """A std_msgs/Header message object."""
    return _T["std_msgs/msg/Header"](stamp=_time(stamp_ns), frame_id=frame_id)


def _pose(position: tuple[float, ...], orientation: tuple[float, ...]) -> Any:
    return _T["geometry_msgs/msg/Pose"](
        position=_T["geometry_msgs/msg/Point"](x=float(position[0]), y=float(position[1]), z=float(position[2])),
        orientation=_T["geometry_msgs/msg/Quaternion"](x=float(orientation[0]), y=float(orientation[1]),
                                                       z=float(orientation[2]), w=float(orientation[3])),
    )


def stamp_of(header: Any, what: str) -> int:
    """Nanoseconds of a deserialised std_msgs/Header, checked."""
    sec, nanosec = int(header.stamp.sec), int(header.stamp.nanosec)
    if not 0 <= sec <= INT32_MAX:
        raise WireError("bad_stamp", f"{what}.header.stamp.sec is {sec}, must be >= 0", field="header.stamp.sec")
    if not 0 <= nanosec < NSEC_PER_SEC:
        raise WireError("bad_stamp", f"{what}.header.stamp.nanosec is {nanosec}, must be < 1e9",
                        field="header.stamp.nanosec")
    return sec * NSEC_PER_SEC + nanosec


# ---------------------------------------------------------------------------------------------
# Inputs (encoders for tests, simulator and replay)


def encode_cloud_cdr(xyz: np.ndarray, roughness: np.ndarray | None, stamp_ns: int, frame_id: str,
                     *, roughness_field: str = "roughness", little_endian: bool = True) -> bytes:
    """sensor_msgs/PointCloud2 of one unordered row: x, y, z (FLOAT32, or FLOAT64 for float64 input)
    and optionally a FLOAT32 ``roughness_field``."""
    fields, point_step, data = pack_points(xyz, roughness, roughness_field=roughness_field)
    n = len(xyz)
    pf = _T["sensor_msgs/msg/PointField"]
    msg = _T[POINTCLOUD2](
        header=header_cdr(stamp_ns, frame_id), height=1, width=n,
        fields=[pf(name=f["name"], offset=f["offset"], datatype=f["datatype"], count=f["count"]) for f in fields],
        is_bigendian=False, point_step=point_step, row_step=point_step * n,
        data=np.frombuffer(data, dtype=np.uint8), is_dense=bool(np.isfinite(np.asarray(xyz)).all()),
    )
    return serialize(msg, POINTCLOUD2, little_endian=little_endian)


#: numpy dtype kind and size -> PointField datatype
_DATATYPE_OF = {(kind, size): code for code, (kind, size) in {
    1: ("i", 1), 2: ("u", 1), 3: ("i", 2), 4: ("u", 2), 5: ("i", 4), 6: ("u", 4), 7: ("f", 4), 8: ("f", 8)}.items()}


def encode_points_cdr(points: np.ndarray, stamp_ns: int, frame_id: str, *, little_endian: bool = True) -> bytes:
    """sensor_msgs/PointCloud2 of a numpy structured array, laid out as the array is: its fields
    (scalars of PointField's eight types), offsets and padding (``itemsize`` is the point step).

    Args:
        points: structured ``(N,)`` (one row) or ``(H, W)`` (an organized cloud, as a driver
            sends it), little-endian fields.
        stamp_ns: header stamp, ns.
        frame_id: header frame.

    Raises:
        ValueError: a field that PointCloud2 cannot hold.
    """
    points = np.asarray(points)
    if points.dtype.names is None or points.ndim not in (1, 2):
        raise ValueError(f"points must be a structured array of 1 or 2 dimensions, got {points.dtype} {points.shape}")
    pf = _T["sensor_msgs/msg/PointField"]
    fields = []
    for name in points.dtype.names:
        ftype, offset = points.dtype.fields[name][:2]
        code = _DATATYPE_OF.get((ftype.kind, ftype.itemsize))
        if code is None or ftype.shape or ftype.byteorder == ">":
            raise ValueError(f"field {name!r} of dtype {ftype} is not a little-endian PointField scalar")
        fields.append(pf(name=name, offset=offset, datatype=code, count=1))
    height, width = (1, points.shape[0]) if points.ndim == 1 else points.shape
    step = points.dtype.itemsize
    xyz_names = [n for n in ("x", "y", "z") if n in points.dtype.names]
    dense = all(bool(np.isfinite(points[n]).all()) for n in xyz_names)
    msg = _T[POINTCLOUD2](
        header=header_cdr(stamp_ns, frame_id), height=height, width=width, fields=fields, is_bigendian=False,
        point_step=step, row_step=step * width, data=np.frombuffer(np.ascontiguousarray(points).tobytes(), np.uint8),
        is_dense=dense,
    )
    return serialize(msg, POINTCLOUD2, little_endian=little_endian)


def encode_pose_cdr(pose: Pose, frame_id: str, *, little_endian: bool = True) -> bytes:
    """geometry_msgs/PoseStamped."""
    msg = _T[POSE_STAMPED](header=header_cdr(pose.stamp_ns, frame_id), pose=_pose(pose.position, pose.orientation))
    return serialize(msg, POSE_STAMPED, little_endian=little_endian)


def encode_odometry_cdr(pose: Pose, frame_id: str, child_frame_id: str = "base_link",
                        *, little_endian: bool = True) -> bytes:
    """nav_msgs/Odometry with zero covariances and twist."""
    zeros36 = np.zeros(36, dtype=np.float64)
    vec = _T["geometry_msgs/msg/Vector3"]
    msg = _T[ODOMETRY](
        header=header_cdr(pose.stamp_ns, frame_id), child_frame_id=child_frame_id,
        pose=_T["geometry_msgs/msg/PoseWithCovariance"](pose=_pose(pose.position, pose.orientation),
                                                         covariance=zeros36),
        twist=_T["geometry_msgs/msg/TwistWithCovariance"](
            twist=_T["geometry_msgs/msg/Twist"](linear=vec(x=0.0, y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=0.0)),
            covariance=zeros36.copy()),
    )
    return serialize(msg, ODOMETRY, little_endian=little_endian)


# ---------------------------------------------------------------------------------------------
# Decoders


def decode_cloud_cdr(payload: bytes | memoryview, *, limits: DecodeLimits = DEFAULT_LIMITS,
                     roughness_field: str = "roughness") -> tuple[int, str, np.ndarray, np.ndarray | None]:
    """``(stamp_ns, frame_id, xyz, roughness)`` of a CDR sensor_msgs/PointCloud2."""
    msg = deserialize(payload, POINTCLOUD2)
    stamp_ns = stamp_of(msg.header, "PointCloud2")
    xyz, roughness = read_points(PointLayout.of(msg), roughness_field=roughness_field, limits=limits)
    return stamp_ns, msg.header.frame_id, xyz, roughness


def decode_pose_cdr(payload: bytes | memoryview, ros_type: str = "auto") -> tuple[int, str, Any]:
    """``(stamp_ns, frame_id, geometry_msgs/Pose)`` of a PoseStamped or an Odometry payload.

    ``ros_type="auto"`` tries PoseStamped, then Odometry: the size check of the deserialiser tells
    them apart (an Odometry is far longer than a PoseStamped with the same frame_id).
    """
    if ros_type not in ("auto", "PoseStamped", "Odometry"):
        raise ValueError(f"ros_type must be 'auto', 'PoseStamped' or 'Odometry', got {ros_type!r}")
    if ros_type == "PoseStamped":
        msg = deserialize(payload, POSE_STAMPED)
        body, what = msg.pose, "PoseStamped"
    elif ros_type == "Odometry":
        msg = deserialize(payload, ODOMETRY)
        body, what = msg.pose.pose, "Odometry"
    else:
        try:
            msg = deserialize(payload, POSE_STAMPED)
            body, what = msg.pose, "PoseStamped"
        except WireError as first:
            try:
                msg = deserialize(payload, ODOMETRY)
            except WireError:
                raise WireError(first.reason, f"neither PoseStamped nor Odometry: {first.detail}") from None
            body, what = msg.pose.pose, "Odometry"
    return stamp_of(msg.header, what), msg.header.frame_id, body


# ---------------------------------------------------------------------------------------------
# Outputs


def encode_occupancy_grid_cdr(snapshot: MapSnapshot, frame_id: str, data: np.ndarray | None = None) -> bytes:
    """nav_msgs/OccupancyGrid of the ``cost`` layer (or of ``data``, int8 on the snapshot's window).

    ``info.width`` = cols (x), ``info.height`` = rows (y), ``info.origin`` = min corner of cell
    ``[0, 0]`` with identity orientation, ``data`` = cost row-major with row 0 at min y: our
    layout is the OccupancyGrid layout, so the bytes go out unchanged (-1 unknown, 0..100).
    """
    cost = np.ascontiguousarray(snapshot.layers[COST] if data is None else data, dtype=np.int8)
    rows, cols = cost.shape
    if (rows, cols) != snapshot.shape:
        raise ValueError(f"data must be {snapshot.shape} like the snapshot, got {cost.shape}")
    ox, oy = snapshot.origin_m
    info = _T["nav_msgs/msg/MapMetaData"](
        map_load_time=_time(snapshot.stamp_ns), resolution=float(snapshot.resolution_m), width=cols, height=rows,
        origin=_pose((ox, oy, 0.0), (0.0, 0.0, 0.0, 1.0)))
    msg = _T[OCCUPANCY_GRID](header=header_cdr(snapshot.stamp_ns, frame_id), info=info, data=cost.reshape(-1))
    return serialize(msg, OCCUPANCY_GRID)


def decode_occupancy_grid_cdr(payload: bytes | memoryview) -> tuple[int, str, float, tuple[float, float], np.ndarray]:
    """``(stamp_ns, frame_id, resolution_m, (origin_x, origin_y), data)`` of a nav_msgs/OccupancyGrid,
    ``data`` int8 ``(height, width)`` with row 0 at the origin's y (the layout
    :func:`encode_occupancy_grid_cdr` writes). Only unrotated grids are read: WireError otherwise."""
    msg = deserialize(payload, OCCUPANCY_GRID)
    info = msg.info
    q = info.origin.orientation
    if (q.x, q.y, q.z) != (0.0, 0.0, 0.0):
        raise WireError("bad_field", "only grids with an unrotated origin are read", field="info.origin")
    rows, cols = int(info.height), int(info.width)
    if msg.data.size != rows * cols:
        raise WireError("bad_data_length", f"{msg.data.size} cells for {rows}x{cols}", field="data")
    if not (math.isfinite(info.resolution) and info.resolution > 0):
        raise WireError("bad_field", f"resolution {info.resolution!r} is not > 0", field="info.resolution")
    data = np.asarray(msg.data, np.int8).reshape(rows, cols)
    return (stamp_of(msg.header, "costmap"), msg.header.frame_id, float(info.resolution),
            (float(info.origin.position.x), float(info.origin.position.y)), data)


def layer_as_float32(name: str, array: np.ndarray) -> np.ndarray:
    """A layer as float32 with unknown cells NaN (grid_map's invalid value)."""
    if array.dtype == np.float32:
        return array
    out = array.astype(np.float32)
    out[~is_known(name, array)] = np.nan
    return out


def encode_grid_map_cdr(snapshot: MapSnapshot, layers: list[str] | tuple[str, ...] | None, frame_id: str) -> bytes:
    """grid_map_msgs/GridMap (ROS 2 definition) of ``layers`` (None: all of the snapshot's)."""
    names = list(snapshot.layers) if layers is None else list(layers)
    missing = [n for n in names if n not in snapshot.layers]
    if missing:
        raise WireError("unknown_layer", f"no layer {missing[0]!r}; have {', '.join(snapshot.layers)}",
                        field="layers")
    rows, cols = snapshot.shape
    r = float(snapshot.resolution_m)
    ox, oy = snapshot.origin_m
    info = _T[GRID_MAP_INFO](resolution=r, length_x=cols * r, length_y=rows * r,
                             pose=_pose((ox + cols * r / 2.0, oy + rows * r / 2.0, 0.0), (0.0, 0.0, 0.0, 1.0)))
    dim = _T["std_msgs/msg/MultiArrayDimension"]
    layout = _T["std_msgs/msg/MultiArrayLayout"](
        dim=[dim(label="column_index", size=rows, stride=rows * cols), dim(label="row_index", size=cols, stride=cols)],
        data_offset=0)
    f32 = _T["std_msgs/msg/Float32MultiArray"]
    data = [f32(layout=layout, data=np.ascontiguousarray(layer_as_float32(n, snapshot.layers[n])[::-1, ::-1]).reshape(-1))
            for n in names]
    msg = _T[GRID_MAP](header=header_cdr(snapshot.stamp_ns, frame_id), info=info, layers=names, basic_layers=[],
                       data=data, outer_start_index=0, inner_start_index=0)
    return serialize(msg, GRID_MAP)


def decode_grid_map_cdr(payload: bytes | memoryview) -> tuple[Any, dict[str, np.ndarray]]:
    """``(message, {layer: float32 (rows, cols) in our row=y convention})`` of a grid_map_msgs/GridMap
    laid out as :func:`encode_grid_map_cdr` writes it (column-major, start indices 0)."""
    msg = deserialize(payload, GRID_MAP)
    out = {}
    for name, arr in zip(msg.layers, msg.data):
        dims = arr.layout.dim
        if len(dims) != 2 or dims[0].label != "column_index" or msg.outer_start_index or msg.inner_start_index:
            raise WireError("bad_field", "only column-major grid maps with start index 0 are read", field="data")
        gm_cols, gm_rows = int(dims[0].size), int(dims[1].size)  # along y, along x
        if arr.data.size != gm_cols * gm_rows:
            raise WireError("bad_data_length", f"layer {name}: {arr.data.size} values for {gm_rows}x{gm_cols}")
        out[name] = arr.data.reshape(gm_cols, gm_rows)[::-1, ::-1]
    return msg, out


def warm_up() -> None:
    """Build now the rosbags (de)serialisers of every message slopemap reads or writes.

    rosbags generates a type's serialiser on its first use, about 10 ms per type here; a service
    calls this before it says it is ready, so that its first map goes out as fast as the rest.
    """
    pose = Pose(0, (0.0, 0.0, 0.0))
    layers = {COST: np.zeros((2, 2), np.int8), SLOPE: np.zeros((2, 2), np.float32)}
    snapshot = MapSnapshot(seq=0, stamp_ns=0, resolution_m=1.0, origin_ix=0, origin_iy=0, vehicle=pose,
                           layers=layers)
    encode_occupancy_grid_cdr(snapshot, "map")
    decode_grid_map_cdr(encode_grid_map_cdr(snapshot, [SLOPE], "map"))
    decode_cloud_cdr(encode_cloud_cdr(np.zeros((1, 3), np.float32), np.zeros(1, np.float32), 0, "map"))
    decode_pose_cdr(encode_pose_cdr(pose, "map"), "auto")
    decode_pose_cdr(encode_odometry_cdr(pose, "map"), "auto")
