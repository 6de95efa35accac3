"""ROS 2 without a bridge, over real Zenoh sessions: plain peers that know only rmw_zenoh's format
(every key below is written out as rmw_zenoh would form it, not taken from slopemap.ros2) talk to
the service as ROS 2 nodes on rmw_zenoh would.

The keys: domain 7, namespace ``robot``, the hashes rosidl prints for each type (sources in
tests/unit/test_ros2_wire.py). The attachment is built by hand as rmw_zenoh's design doc lays it out.
"""

from __future__ import annotations

import struct
import threading
import time

import numpy as np
import zenoh
import zenoh.ext
from rosbags.typesys import Stores, get_typestore

import svc
from slopemap import wire
from slopemap.core.pose import Pose

DOMAIN = 7
COSTMAP_KEY = ("7/robot/slope_map/costmap/nav_msgs::msg::dds_::OccupancyGrid_/"
               "RIHS01_8d348150c12913a31ee0ec170fbf25089e4745d17035792a1ba94d6f0bc0cfc7")
FILTER_INFO_KEY = ("7/robot/slope_map/speed_filter_info/nav2_msgs::msg::dds_::CostmapFilterInfo_/"
                   "RIHS01_61ce391bf7690f76a331c01c9d5ce8ca71e6c99273b9fb75e48380f05c6dfdc8")
CLOUD_KEY = ("7/robot/ground_cloud/sensor_msgs::msg::dds_::PointCloud2_/"
             "RIHS01_9198cabf7da3796ae6fe19c4cb3bdd3525492988c70522628af5daa124bae2b5")
ODOM_KEY = ("7/robot/pose/nav_msgs::msg::dds_::Odometry_/"
            "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0")
TF_STATIC_KEY = ("7/tf_static/tf2_msgs::msg::dds_::TFMessage_/"
                 "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087")
GRAPH = "@ros2_lv/7/**"
FLAGS = ("--set", "ros2.enabled=true", "--set", "ros2.domain_id=7", "--set", "compute.kernels=numpy",
         "--set", "input.pose_type=Odometry")
ROS2 = get_typestore(Stores.ROS2_JAZZY)


def rmw_attachment(seq: int, gid: bytes) -> bytes:
    """rmw_zenoh's attachment: int64 sequence number, int64 source timestamp, GID length, GID."""
    return struct.pack("<qq", seq, time.time_ns()) + bytes([16]) + gid


def graph(session: zenoh.Session) -> list[str]:
    return [str(r.ok.key_expr) for r in session.liveliness().get(GRAPH, timeout=2.0) if r.ok is not None]


def tf_static_payload() -> bytes:
    t = ROS2.types
    stamp = t["builtin_interfaces/msg/Time"](sec=0, nanosec=0)
    ts = t["geometry_msgs/msg/TransformStamped"](
        header=t["std_msgs/msg/Header"](stamp=stamp, frame_id="base_link"), child_frame_id="lidar",
        transform=t["geometry_msgs/msg/Transform"](translation=t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=1.5),
                                                   rotation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0,
                                                                                              w=1.0)))
    return bytes(ROS2.serialize_cdr(t["tf2_msgs/msg/TFMessage"](transforms=[ts]), "tf2_msgs/msg/TFMessage"))


def test_a_ros2_peer_maps_its_cloud_and_odometry_and_reads_the_costmap_and_the_graph(service):
    proc, session = service(*FLAGS)
    costmaps = svc.Collector()
    attachments: list[bytes | None] = []
    lock = threading.Lock()

    def on_costmap(sample: zenoh.Sample) -> None:
        with lock:
            attachments.append(None if sample.attachment is None else sample.attachment.to_bytes())
        costmaps(sample)

    sub = session.declare_subscriber(COSTMAP_KEY, on_costmap)
    # a static_transform_publisher: reliable and transient local, so, as rmw_zenoh declares it, an
    # advanced publisher with a cache, publisher detection and sporadic heartbeats
    tf_pub = zenoh.ext.declare_advanced_publisher(
        session, TF_STATIC_KEY, cache=zenoh.ext.CacheConfig(1), publisher_detection=True,
        sample_miss_detection=zenoh.ext.MissDetectionConfig(sporadic_heartbeat=1.0))
    tf_pub.put(tf_static_payload(), attachment=rmw_attachment(1, bytes(range(16))))
    time.sleep(0.5)

    tokens = graph(session)
    zid = tokens[0].split("/")[2]
    assert f"@ros2_lv/7/{zid}/0/0/NN/%/%/slopemap" in tokens
    assert any(t.startswith(f"@ros2_lv/7/{zid}/0/") and t.endswith(
        "/MP/%/%/slopemap/%robot%slope_map%costmap/nav_msgs::msg::dds_::OccupancyGrid_/"
        "RIHS01_8d348150c12913a31ee0ec170fbf25089e4745d17035792a1ba94d6f0bc0cfc7/:1:,1:,:,:,,") for t in tokens)
    assert any(t.endswith("/MS/%/%/slopemap/%robot%ground_cloud/sensor_msgs::msg::dds_::PointCloud2_/"
                          "RIHS01_9198cabf7da3796ae6fe19c4cb3bdd3525492988c70522628af5daa124bae2b5/2::,5:,:,:,,")
               for t in tokens)
    assert any("/MS/%/%/slopemap/%robot%pose/nav_msgs::msg::dds_::Odometry_/" in t for t in tokens)
    assert any("/MS/%/%/slopemap/%tf_static/tf2_msgs::msg::dds_::TFMessage_/" in t and t.endswith("/:1:,1:,:,:,,")
               for t in tokens)

    # a 10 deg ramp seen by a LiDAR 1.5 m above base_link (the /tf_static above), the vehicle at the origin
    ramp = svc.ramp_cloud(step_m=0.12)
    in_lidar = (ramp - np.array([0.0, 0.0, 1.5], np.float32)).astype(np.float32)
    gid = bytes(range(100, 116))
    t0 = time.time_ns()
    for i in range(2):
        stamp = t0 + i * 100_000_000
        for j, dt in enumerate((-50_000_000, 50_000_000)):
            session.put(ODOM_KEY, wire.encode_odometry_cdr(Pose(stamp + dt, (0.0, 0.0, 0.0)), "odom"),
                        attachment=rmw_attachment(2 * i + j + 1, gid))
        time.sleep(0.05)
        session.put(CLOUD_KEY, wire.encode_cloud_cdr(in_lidar, None, stamp, "lidar"),
                    attachment=rmw_attachment(i + 1, gid), congestion_control=zenoh.CongestionControl.BLOCK)
        time.sleep(0.3)
    assert svc.wait_for(lambda: costmaps.items(), timeout=10.0), proc.log_text()

    key, payload, _, _ = costmaps.items()[-1]
    assert key == COSTMAP_KEY
    grid = ROS2.deserialize_cdr(payload, "nav_msgs/msg/OccupancyGrid")
    assert grid.header.frame_id == "odom" and grid.info.width == grid.info.height == 167
    cost = np.asarray(grid.data, np.int8)
    assert (cost == 0).sum() > 1000, "the ramp is mapped as known free ground"
    seq, stamp_ns, length = struct.unpack("<qqB", attachments[-1][:17])
    assert len(attachments[-1]) == 33 and length == 16 and seq == len(attachments)
    assert abs(stamp_ns - time.time_ns()) < 30 * 10**9
    sub.undeclare()
    tf_pub.undeclare()


def test_a_late_subscriber_gets_the_transient_local_costmap_and_filter_info_and_the_tokens_go_at_stop(service):
    proc, session = service(*FLAGS)
    t0 = time.time_ns()
    for dt in (-50_000_000, 50_000_000):
        session.put(ODOM_KEY, wire.encode_odometry_cdr(Pose(t0 + dt, (0.0, 0.0, 0.0)), "odom"))
    time.sleep(0.05)
    session.put(CLOUD_KEY, wire.encode_cloud_cdr(svc.ramp_cloud(step_m=0.12), None, t0, "odom"),
                congestion_control=zenoh.CongestionControl.BLOCK)
    status = svc.Collector()
    status_sub = session.declare_subscriber("robot/slope_map/status", status)
    assert svc.wait_for(lambda: (s := status.latest_status()) and s.counters["clouds_processed"] >= 1,
                        timeout=10.0), proc.log_text()
    status_sub.undeclare()

    # joins after the map went out: as an rmw_zenoh transient-local subscription does
    late = []
    subs = [zenoh.ext.declare_advanced_subscriber(
        session, key, lambda s, key=key: late.append((key, s.payload.to_bytes())),
        history=zenoh.ext.HistoryConfig(detect_late_publishers=True, max_samples=1), subscriber_detection=True)
        for key in (COSTMAP_KEY, FILTER_INFO_KEY)]
    assert svc.wait_for(lambda: {k for k, _ in late} == {COSTMAP_KEY, FILTER_INFO_KEY}, timeout=5.0), late
    costmap = next(p for k, p in late if k == COSTMAP_KEY)
    assert ROS2.deserialize_cdr(costmap, "nav_msgs/msg/OccupancyGrid").info.width == 167
    info = next(p for k, p in late if k == FILTER_INFO_KEY)
    from slopemap.wire.cdr import TYPESTORE  # nav2_msgs is not in rosbags' stores
    assert TYPESTORE.deserialize_cdr(info, "nav2_msgs/msg/CostmapFilterInfo").filter_mask_topic == \
        "/robot/slope_map/speed_mask"
    for sub in subs:
        sub.undeclare()

    assert len(graph(session)) == 1 + 4 + 1 + 1 + 1  # node, 4 outputs, cloud, odometry, /tf_static
    proc.stop()
    assert svc.wait_for(lambda: not graph(session), timeout=5.0), graph(session)
