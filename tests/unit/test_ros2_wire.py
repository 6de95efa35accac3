"""rmw_zenoh's dialect (slopemap.ros2) against what real ROS 2 installations and rmw_zenoh itself
printed. Every expected value is a literal copied from public material, its source named beside it;
none is produced by the code under test.

Sources:
- ros2/rmw_zenoh, docs/design.md ("Topic and Service name mapping to Zenoh key expressions" and
  "Graph Cache"): data keys and liveliness tokens of the demo_nodes_cpp talker and listener; the
  attachment layout ("8 bytes ... sequence number, 8 bytes ... timestamp, 1 byte for the length of
  the publisher GID (currently always 16), 16 bytes for the publisher GID").
- ros2/rmw_zenoh, rmw_zenoh_cpp/src/detail/qos.cpp: the defaults left out of a token's QoS field.
- xblick/xblick, tests/test_ros.py: tokens, a data key and a sample's attachment captured from ROS 2
  Jazzy (rmw_zenoh_cpp 0.2.13) demo nodes and tf2_ros' static_transform_publisher, and a Lyrical
  (rmw_zenoh_cpp 0.10.6) token with the GID rmw_zenoh put in its samples.
- hpmicro/hpm_sdk, middleware/microros/kilted/include/<pkg>/<pkg>/msg/detail/<type>__description.c:
  type hashes that rosidl_generator_c wrote for ROS 2 Kilted.
- PlutoXXIV/repoams, build/nav2_msgs/rosidl_generator_c/nav2_msgs/msg/detail/
  costmap_filter_info__description.c: the hash rosidl_generator_c wrote for nav2_msgs.
- protkjj/space (commit 27b4de2d), ros2_ws/src/build/space_msgs/rosidl_generator_type_description/
  space_msgs/msg/TraversabilityScore.json, "type_hashes": the hashes of grid_map_msgs/msg/GridMap
  and GridMapInfo that rosidl_generator_type_description wrote when space_msgs, whose messages
  nest a GridMap, was built against ROS 2 Jazzy's grid_map_msgs (the include path that
  ros2_ws/src/build/space_msgs/rosidl_generator_type_description__arguments.json names);
  rosidl_generator_c wrote the same bytes as grid_map_msgs__msg__GridMap__EXPECTED_HASH into
  ros2_ws/src/build/space_msgs/rosidl_generator_c/space_msgs/msg/detail/
  traversability_score__description.c.
"""

from __future__ import annotations

import pytest
from rosbags.typesys import Stores, get_typestore
import zenoh.ext

from slopemap.ros2 import attachment, graph, typehash, types
from slopemap.ros2.graph import NodeName, Qos

# ------------------------------------------------------------------ type hashes

PUBLISHED_HASHES = {
    # ros2/rmw_zenoh docs/design.md, the chatter key; also xblick/xblick tests/test_ros.py CHATTER_KEY
    "std_msgs/msg/String": "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
    # hpmicro/hpm_sdk middleware/microros/kilted/include/nav_msgs/nav_msgs/msg/detail/occupancy_grid__description.c
    "nav_msgs/msg/OccupancyGrid": "RIHS01_8d348150c12913a31ee0ec170fbf25089e4745d17035792a1ba94d6f0bc0cfc7",
    # hpmicro/hpm_sdk middleware/microros/kilted/include/nav_msgs/nav_msgs/msg/detail/odometry__description.c
    "nav_msgs/msg/Odometry": "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
    # hpmicro/hpm_sdk middleware/microros/kilted/include/sensor_msgs/sensor_msgs/msg/detail/point_cloud2__description.c
    "sensor_msgs/msg/PointCloud2": "RIHS01_9198cabf7da3796ae6fe19c4cb3bdd3525492988c70522628af5daa124bae2b5",
    # hpmicro/hpm_sdk middleware/microros/kilted/include/geometry_msgs/geometry_msgs/msg/detail/pose_stamped__description.c
    "geometry_msgs/msg/PoseStamped": "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
    # xblick/xblick tests/test_ros.py STATIC_TF: the token of tf2_ros' static_transform_publisher (Jazzy)
    "tf2_msgs/msg/TFMessage": "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
    # PlutoXXIV/repoams build/nav2_msgs/rosidl_generator_c/nav2_msgs/msg/detail/costmap_filter_info__description.c
    "nav2_msgs/msg/CostmapFilterInfo": "RIHS01_61ce391bf7690f76a331c01c9d5ce8ca71e6c99273b9fb75e48380f05c6dfdc8",
    # protkjj/space ros2_ws/src/build/space_msgs/rosidl_generator_type_description/space_msgs/msg/
    # TraversabilityScore.json, type_hashes (built against ROS 2 Jazzy's grid_map_msgs)
    "grid_map_msgs/msg/GridMap": "RIHS01_343b0e72887541beda6b035cc053f2d6fffaad9d6dcb2773c15a808dfca31fde",
    # the same file: the GridMap's info field, a type of its own
    "grid_map_msgs/msg/GridMapInfo": "RIHS01_0a36d6b5bc9af8463d1d5a5008ef9fcac0c1373ba090f80c3594e47cc565b745",
}


@pytest.mark.parametrize("type_name", sorted(PUBLISHED_HASHES))
def test_type_hash_is_the_published_one(type_name):
    assert types.type_hash(type_name) == PUBLISHED_HASHES[type_name]


def test_every_type_on_a_topic_has_a_published_hash():
    assert set(types.USED) <= set(PUBLISHED_HASHES)


def test_the_hash_agrees_with_rosbags_own_rihs01_on_other_types():
    """A second implementation (rosbags' Typestore.hash_rihs01) on types with arrays, bounded strings
    and constants, which the published list does not exercise."""
    store = get_typestore(Stores.ROS2_JAZZY)
    for t in ("sensor_msgs/msg/CameraInfo", "sensor_msgs/msg/Imu", "std_msgs/msg/Empty", "rcl_interfaces/msg/Log",
              "diagnostic_msgs/msg/DiagnosticArray", "visualization_msgs/msg/MarkerArray"):
        assert typehash.rihs01(store.fielddefs, t) == store.hash_rihs01(t), t


# ------------------------------------------------------------------ keys and tokens

CHATTER = "/chatter"
STRING_HASH = PUBLISHED_HASHES["std_msgs/msg/String"]


def test_data_keys_of_rmw_zenohs_design():
    # ros2/rmw_zenoh docs/design.md, "Topic and Service name mapping to Zenoh key expressions"
    assert graph.data_key(0, CHATTER, "std_msgs/msg/String", STRING_HASH) == (
        "0/chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18")
    assert graph.data_key(0, "/robot1/chatter", "std_msgs/msg/String", STRING_HASH) == (
        "0/robot1/chatter/std_msgs::msg::dds_::String_/"
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18")
    # xblick/xblick tests/test_ros.py CHATTER_KEY (captured, domain 87)
    assert graph.data_key(87, CHATTER, "std_msgs/msg/String", STRING_HASH) == (
        "87/chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18")


def test_node_tokens_of_rmw_zenohs_design_and_a_capture():
    # ros2/rmw_zenoh docs/design.md, "Graph Cache": the listener node
    assert graph.node_token(2, "aac3178e146ba6f1fc6e6a4085e77f21", 0, NodeName("listener")) == (
        "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener")
    # xblick/xblick tests/test_ros.py TALKER_NODE
    assert graph.node_token(87, "78cf7f7f723020cd89f943acf3eb2710", 0, NodeName("talker")) == (
        "@ros2_lv/87/78cf7f7f723020cd89f943acf3eb2710/0/0/NN/%/%/talker")


def test_publisher_and_subscription_tokens_of_rmw_zenohs_design():
    # ros2/rmw_zenoh docs/design.md, "Graph Cache": listener's subscription, talker's publisher
    sub = graph.Endpoint(graph.SUBSCRIPTION, CHATTER, "std_msgs/msg/String", STRING_HASH, Qos(depth=10))
    assert sub.token(2, "aac3178e146ba6f1fc6e6a4085e77f21", 0, 10, NodeName("listener")) == (
        "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/10/MS/%/%/listener/%chatter/std_msgs::msg::dds_::String_/"
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,10:,:,:,,")
    pub = graph.Endpoint(graph.PUBLISHER, CHATTER, "std_msgs/msg/String", STRING_HASH, Qos(depth=7))
    assert pub.token(2, "8b20917502ee955ac4476e0266340d5c", 0, 10, NodeName("talker")) == (
        "@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/"
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,7:,:,:,,")


def test_transient_local_and_lifespan_tokens_of_captured_jazzy_nodes():
    # xblick/xblick tests/test_ros.py STATIC_TF (tf2_ros static_transform_publisher, Jazzy)
    tf = graph.Endpoint(graph.PUBLISHER, "/tf_static", "tf2_msgs/msg/TFMessage", PUBLISHED_HASHES["tf2_msgs/msg/TFMessage"],
                        graph.TF_STATIC)
    assert tf.token(87, "35014fbe89d585c32f08f47d73e62323", 0, 11,
                    NodeName("static_transform_publisher_QjRTOJWJVsBx8onc")) == (
        "@ros2_lv/87/35014fbe89d585c32f08f47d73e62323/0/11/MP/%/%/static_transform_publisher_QjRTOJWJVsBx8onc/"
        "%tf_static/tf2_msgs::msg::dds_::TFMessage_/RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe8"
        "5d020f087/:1:,1:,:,:,,")
    # xblick/xblick tests/test_ros.py TALKER_ROSOUT: /rosout, transient local, depth 1000, lifespan 10 s
    rosout = Qos(durability=graph.TRANSIENT_LOCAL, depth=1000, lifespan=(10, 0))
    assert rosout.keyexpr() == ":1:,1000:,:10,0:,,"
    # xblick/xblick tests/test_ros.py test_qos_strings: sensor data (best effort, depth 5)
    assert graph.SENSOR_DATA.keyexpr() == "2::,5:,:,:,,"
    assert Qos().keyexpr() == "::,:,:,:,,"


def test_names_are_mangled_and_namespaced():
    node = NodeName("slopemap", "/fleet/truck1")
    assert graph.node_token(0, "ab", 0, node) == "@ros2_lv/0/ab/0/0/NN/%/%fleet%truck1/slopemap"
    assert graph.mangle("/robot/slope_map/costmap") == "%robot%slope_map%costmap"
    assert graph.topic_of_key("robot/slope_map/costmap") == "/robot/slope_map/costmap"
    assert graph.dds_type_name("nav2_msgs/msg/CostmapFilterInfo") == "nav2_msgs::msg::dds_::CostmapFilterInfo_"
    for bad in ("robot/lidar/*", "robot/3d"):
        with pytest.raises(graph.Ros2NameError):
            graph.topic_of_key(bad)
    with pytest.raises(graph.Ros2NameError):
        NodeName("slope-map")


def test_domain_id_from_config_then_environment_then_zero():
    assert graph.domain_id(None, {}) == 0
    assert graph.domain_id(None, {"ROS_DOMAIN_ID": ""}) == 0
    assert graph.domain_id(None, {"ROS_DOMAIN_ID": "42"}) == 42
    assert graph.domain_id(7, {"ROS_DOMAIN_ID": "42"}) == 7
    for bad in ("x", "-1", "233"):
        with pytest.raises(graph.Ros2NameError, match="ROS_DOMAIN_ID"):
            graph.domain_id(None, {"ROS_DOMAIN_ID": bad})


# ------------------------------------------------------------------ attachment and GID

# xblick/xblick tests/test_ros.py: the attachment of the talker's third chatter sample (rmw_zenoh_cpp
# 0.2.13), and the token of the publisher that sent it
CHATTER_ATTACHMENT = bytes.fromhex("0300000000000000dca5f02d39ace8181031b1bb10e2fda68e3b7018e216540748")
TALKER_CHATTER = ("@ros2_lv/87/78cf7f7f723020cd89f943acf3eb2710/0/11/MP/%/%/talker/%chatter/std_msgs::msg::dds_::"
                  "String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,7:,:,:,,")
# xblick/xblick tests/test_ros.py: a Lyrical (rmw_zenoh_cpp 0.10.6) publisher token and its samples' GID
LYRICAL_CAM2IMAGE = ("@ros2_lv/77/1b98790c445491809533e78cc3304fd5/0/10/MP/%/%/cam2image/%lyrg%image_raw/sensor_msgs::"
                     "msg::dds_::Image_/RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47/"
                     "::2,10:,:,:,,/backends:cpu:")
LYRICAL_CAM2IMAGE_GID = "3d71c655915d7801d6885bcb18590281"


def test_a_captured_attachment_decodes_and_encodes_back():
    seq, stamp, gid = attachment.decode(CHATTER_ATTACHMENT)
    assert seq == 3 and stamp > 1_700_000_000 * 10**9
    assert gid == bytes.fromhex("31b1bb10e2fda68e3b7018e216540748")
    assert attachment.encode(seq, stamp, gid) == CHATTER_ATTACHMENT
    for bad in (b"", CHATTER_ATTACHMENT[:-1], CHATTER_ATTACHMENT[:16] + b"\x0f" + CHATTER_ATTACHMENT[17:]):
        with pytest.raises(attachment.AttachmentError):
            attachment.decode(bad)


def test_the_attachment_is_what_zenohs_serializer_reads_as_int64_int64_bytes():
    """zenoh-python's own z_deserialize, an implementation of the serializer rmw_zenoh uses."""
    raw = attachment.encode(7, 1_700_000_000_123_456_789, bytes(range(16)))
    seq, stamp, gid = zenoh.ext.z_deserialize(tuple[zenoh.ext.Int64, zenoh.ext.Int64, bytes], zenoh.ZBytes(raw))
    assert (seq, stamp, gid) == (7, 1_700_000_000_123_456_789, bytes(range(16)))


def test_the_gid_is_the_one_rmw_zenoh_puts_in_its_samples():
    assert attachment.entity_gid(TALKER_CHATTER) == CHATTER_ATTACHMENT[17:]
    assert attachment.entity_gid(LYRICAL_CAM2IMAGE).hex() == LYRICAL_CAM2IMAGE_GID


# ------------------------------------------------------------------ configuration


def test_ros2_keys_are_checked_and_errors_name_the_key(tmp_path):
    from slopemap.config import ConfigError, load

    assert load(environ={}).config.ros2.enabled is False
    assert load(environ={"SLOPEMAP_ROS2__ENABLED": "true"}).config.ros2.node_name == "slopemap"
    bad = tmp_path / "bad.toml"
    bad.write_text('[ros2]\nenabled = true\n[[input.clouds]]\nkey = "{ns}/lidar/*"\n')
    with pytest.raises(ConfigError, match="input.clouds"):
        load(file=str(bad), environ={})
    for key, value, where in (("node_name", '"slope-map"', "ros2.node_name"), ("namespace", '"robot"', "ros2.namespace"),
                              ("domain_id", "300", "ros2.domain_id")):
        bad.write_text(f"[ros2]\n{key} = {value}\n")
        with pytest.raises(ConfigError, match=where):
            load(file=str(bad), environ={})
