"""ROS 2 CDR: rosbags' bytes decode, ours deserialise with rosbags, map outputs keep their conventions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slopemap.core.layers import ALL, COST, DTYPE, LETHAL, SLOPE, is_known
from slopemap.core.pose import Pose, yaw_quaternion
from slopemap.core.snapshot import MapSnapshot
from slopemap.wire import (
    WireError,
    decode_cloud,
    decode_grid_map_cdr,
    decode_pose,
    detect_format,
    encode_cloud_cdr,
    encode_grid_map_cdr,
    encode_occupancy_grid_cdr,
    encode_odometry_cdr,
    encode_pose_cdr,
)
from slopemap.wire.cdr import TYPESTORE

T = TYPESTORE.types


def snapshot(rows=5, cols=7, origin=(-3, 10), resolution=0.5, seed=0):
    rng = np.random.default_rng(seed)
    layers = {}
    for name in ALL:
        dt = DTYPE[name]
        if dt == np.float32:
            a = rng.normal(size=(rows, cols)).astype(np.float32)
            a[0, 1] = np.nan
        elif dt == np.uint8:
            a = rng.choice(np.array([0, 1, 255], np.uint8), size=(rows, cols))
        elif dt == np.uint16:
            a = rng.choice(np.array([0, 5, 0x8001, 0xFFFF], np.uint16), size=(rows, cols))
        else:
            a = rng.choice(np.array([-1, 0, 37, 100], np.int8), size=(rows, cols))
        a.flags.writeable = False
        layers[name] = a
    return MapSnapshot(seq=3, stamp_ns=1_700_000_123_000_000_456, resolution_m=resolution, origin_ix=origin[0],
                       origin_iy=origin[1], vehicle=Pose(0, (1.0, 2.0, 0.5), yaw_quaternion(0.3)), layers=layers)


def header(sec=17, nanosec=5, frame="odom"):
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame)


def ros_pose(p=(1.5, -2.0, 0.25), q=(0.0, 0.0, math.sin(0.2), math.cos(0.2))):
    return T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
                                       orientation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]))


def pose_stamped_bytes(**kw):
    q = kw.pop("q", None)
    msg = T["geometry_msgs/msg/PoseStamped"](header=header(**kw), pose=ros_pose(q=q) if q else ros_pose())
    return bytes(TYPESTORE.serialize_cdr(msg, "geometry_msgs/msg/PoseStamped"))


def odometry_bytes(little_endian=True):
    z = np.zeros(36)
    vec = T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
    msg = T["nav_msgs/msg/Odometry"](
        header=header(), child_frame_id="base_link",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=ros_pose(), covariance=z),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](linear=vec, angular=vec), covariance=z))
    return bytes(TYPESTORE.serialize_cdr(msg, "nav_msgs/msg/Odometry", little_endian=little_endian))


def test_encapsulation_header_and_detection():
    le = pose_stamped_bytes()
    assert le[:4] == b"\x00\x01\x00\x00" and detect_format(le) == "cdr"
    assert encode_pose_cdr(Pose(1, (0.0, 0.0, 0.0)), "map")[:4] == b"\x00\x01\x00\x00"
    assert encode_occupancy_grid_cdr(snapshot(), "map")[:4] == b"\x00\x01\x00\x00"
    be = odometry_bytes(little_endian=False)
    assert be[:4] == b"\x00\x00\x00\x00" and detect_format(be) == "cdr"


@pytest.mark.parametrize("ros_type", ["auto", "PoseStamped"])
def test_rosbags_pose_stamped_decodes(ros_type):
    frame, pose = decode_pose(pose_stamped_bytes(), ros_type=ros_type)
    assert frame == "odom" and pose.stamp_ns == 17_000_000_005
    assert pose.position == (1.5, -2.0, 0.25)
    assert pose.orientation == (0.0, 0.0, math.sin(0.2), math.cos(0.2))


@pytest.mark.parametrize("ros_type", ["auto", "Odometry"])
@pytest.mark.parametrize("little_endian", [True, False])
def test_rosbags_odometry_decodes(ros_type, little_endian):
    frame, pose = decode_pose(odometry_bytes(little_endian), ros_type=ros_type)
    assert frame == "odom" and pose.position == (1.5, -2.0, 0.25) and pose.stamp_ns == 17_000_000_005


def test_wrong_ros_type_is_rejected():
    with pytest.raises(WireError):
        decode_pose(odometry_bytes(), ros_type="PoseStamped")
    with pytest.raises(WireError):
        decode_pose(pose_stamped_bytes(), ros_type="Odometry")


def test_bad_poses_from_rosbags_are_rejected():
    with pytest.raises(WireError) as exc:
        decode_pose(pose_stamped_bytes(q=(0.0, 0.0, 0.0, 0.0)))
    assert exc.value.reason == "non_unit_quaternion" and "zero" in str(exc.value)
    with pytest.raises(WireError) as exc:
        decode_pose(pose_stamped_bytes(q=(0.0, 0.0, 0.0, 1.01)))
    assert exc.value.reason == "non_unit_quaternion"
    with pytest.raises(WireError) as exc:
        decode_pose(pose_stamped_bytes(sec=-1))
    assert exc.value.reason == "bad_stamp"
    with pytest.raises(WireError) as exc:
        decode_pose(pose_stamped_bytes(nanosec=1_000_000_000))
    assert exc.value.reason == "bad_stamp"
    with pytest.raises(WireError) as exc:
        decode_pose(pose_stamped_bytes(q=(0.0, 0.0, float("nan"), 1.0)))
    assert exc.value.reason == "non_finite"


def test_small_quaternion_error_is_normalised():
    _, pose = decode_pose(pose_stamped_bytes(q=(0.0, 0.0, 0.0, 1.0005)))
    assert pose.orientation == (0.0, 0.0, 0.0, 1.0)


def test_our_pose_encoders_deserialise_with_rosbags():
    pose = Pose(1_234_567_890_123, (3.0, 4.0, 5.0), yaw_quaternion(-1.0))
    msg = TYPESTORE.deserialize_cdr(encode_pose_cdr(pose, "map"), "geometry_msgs/msg/PoseStamped")
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id) == (1234, 567_890_123, "map")
    assert (msg.pose.position.x, msg.pose.orientation.z) == (3.0, pose.orientation[2])
    odo = TYPESTORE.deserialize_cdr(encode_odometry_cdr(pose, "map"), "nav_msgs/msg/Odometry")
    assert odo.child_frame_id == "base_link" and odo.pose.pose.position.y == 4.0
    assert decode_pose(encode_odometry_cdr(pose, "map"))[1] == pose


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_our_cloud_encoder_deserialises_with_rosbags(dtype):
    rng = np.random.default_rng(4)
    xyz, rough = rng.normal(size=(50, 3)).astype(dtype), rng.random(50).astype(np.float32)
    payload = encode_cloud_cdr(xyz, rough, 5_000_000_007, "velodyne")
    msg = TYPESTORE.deserialize_cdr(payload, "sensor_msgs/msg/PointCloud2")
    assert [f.name for f in msg.fields] == ["x", "y", "z", "roughness"]
    assert msg.width * msg.point_step == msg.row_step == len(msg.data)
    cloud = decode_cloud(payload)
    assert cloud.xyz.dtype == dtype and cloud.stamp_ns == 5_000_000_007
    np.testing.assert_array_equal(cloud.xyz, xyz)
    np.testing.assert_array_equal(cloud.roughness, rough)


def test_trailing_padding_is_accepted_but_junk_is_not():
    payload = encode_pose_cdr(Pose(1, (0.0, 0.0, 0.0)), "map")
    assert decode_pose(payload + b"\x00\x00")[1].stamp_ns == 1
    with pytest.raises(WireError):
        decode_pose(payload + bytes(16))


def test_occupancy_grid_follows_the_ros_convention():
    snap = snapshot()
    msg = TYPESTORE.deserialize_cdr(encode_occupancy_grid_cdr(snap, "map"), "nav_msgs/msg/OccupancyGrid")
    assert msg.header.frame_id == "map"
    assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == snap.stamp_ns
    assert (msg.info.width, msg.info.height) == (7, 5)
    assert msg.info.resolution == 0.5
    assert (msg.info.origin.position.x, msg.info.origin.position.y) == (-1.5, 5.0)
    assert msg.info.origin.orientation.w == 1.0
    # OccupancyGrid: cell (i = col, j = row) is data[j * width + i] and covers
    # origin + ((i, j) + 0.5) * resolution; compare with the map's own cell lookup.
    cost = snap.layers[COST]
    for j in range(5):
        for i in range(7):
            x = msg.info.origin.position.x + (i + 0.5) * msg.info.resolution
            y = msg.info.origin.position.y + (j + 0.5) * msg.info.resolution
            assert msg.data[j * msg.info.width + i] == cost[snap.cell_of(x, y)]


def test_grid_map_follows_the_grid_map_convention():
    snap = snapshot()
    names = [SLOPE, LETHAL, COST]
    msg = TYPESTORE.deserialize_cdr(encode_grid_map_cdr(snap, names, "map"), "grid_map_msgs/msg/GridMap")
    assert list(msg.layers) == names and list(msg.basic_layers) == []
    assert msg.header.frame_id == "map" and msg.info.resolution == 0.5
    assert (msg.info.length_x, msg.info.length_y) == (3.5, 2.5)
    cx, cy = msg.info.pose.position.x, msg.info.pose.position.y
    assert (cx, cy) == (-1.5 + 1.75, 5.0 + 1.25)
    assert (msg.outer_start_index, msg.inner_start_index) == (0, 0)
    for name, arr in zip(msg.layers, msg.data):
        d0, d1 = arr.layout.dim
        assert (d0.label, d0.size, d0.stride) == ("column_index", 5, 35)
        assert (d1.label, d1.size, d1.stride) == ("row_index", 7, 7)
        # grid_map: matrix (rows along x, cols along y) stored column-major; index (i, j) has its
        # centre at position + (length/2 - res/2) - res * (i, j).
        n_i, n_j = d1.size, d0.size
        matrix = arr.data.reshape(n_j, n_i).T
        src = snap.layers[name]
        for i in range(n_i):
            for j in range(n_j):
                x = cx + msg.info.length_x / 2 - 0.25 - 0.5 * i
                y = cy + msg.info.length_y / 2 - 0.25 - 0.5 * j
                want = src[snap.cell_of(x, y)]
                got = matrix[i, j]
                if is_known(name, np.asarray(want)):
                    assert got == np.float32(want)
                else:
                    assert np.isnan(got)
    _, arrays = decode_grid_map_cdr(encode_grid_map_cdr(snap, None, "map"))
    assert list(arrays) == list(snap.layers)
    np.testing.assert_array_equal(arrays[SLOPE], snap.layers[SLOPE])


def test_grid_map_type_matches_the_ros2_definition():
    fields = [name for name, _ in TYPESTORE.fielddefs["grid_map_msgs/msg/GridMap"][1]]
    assert fields == ["header", "info", "layers", "basic_layers", "data", "outer_start_index", "inner_start_index"]
    info = [name for name, _ in TYPESTORE.fielddefs["grid_map_msgs/msg/GridMapInfo"][1]]
    assert info == ["resolution", "length_x", "length_y", "pose"]


def test_unknown_layer_is_refused():
    with pytest.raises(WireError) as exc:
        encode_grid_map_cdr(snapshot(), ["nope"], "map")
    assert exc.value.reason == "unknown_layer"
