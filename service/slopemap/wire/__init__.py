"""The wire contract: message models, msgpack and ROS 2 CDR codecs, strict decoding.

See ``schemas/README.md`` for the messages, their units and conventions, and ``docs/design.md``,
sections "Keys" and "Messages".
"""

from slopemap.wire.cdr import (
    decode_grid_map_cdr,
    decode_occupancy_grid_cdr,
    encode_cloud_cdr,
    encode_grid_map_cdr,
    encode_occupancy_grid_cdr,
    encode_odometry_cdr,
    encode_pose_cdr,
)
from slopemap.wire.cdr import warm_up as warm_up_cdr
from slopemap.wire.decode import (
    ENCODING_CDR,
    ENCODING_MSGPACK,
    FORMAT_CDR,
    FORMAT_MSGPACK,
    Cloud,
    decode_cloud,
    peek_stamp_ns,
    decode_pose,
    detect_format,
)
from slopemap.wire.errors import DecodeLimits, WireError
from slopemap.wire.jsonsafe import json_safe
from slopemap.wire.messages import GridMap, GroundCloud, PoseMessage, Status, Tile
from slopemap.wire.nav2 import encode_costmap_filter_info_cdr, encode_speed_mask_cdr, speed_mask
from slopemap.wire.msgpack_codec import (
    decode_gridmap,
    decode_status,
    decode_tile,
    encode_cloud_msgpack,
    encode_gridmap,
    encode_message,
    encode_pose_msgpack,
    encode_status,
    encode_tile,
    encode_tiles,
    gridmap_arrays,
)
from slopemap.wire.pointcloud import pack_points, read_points

__all__ = [
    "ENCODING_CDR",
    "ENCODING_MSGPACK",
    "FORMAT_CDR",
    "FORMAT_MSGPACK",
    "Cloud",
    "DecodeLimits",
    "GridMap",
    "GroundCloud",
    "PoseMessage",
    "Status",
    "Tile",
    "WireError",
    "decode_cloud",
    "peek_stamp_ns",
    "json_safe",
    "decode_grid_map_cdr",
    "decode_occupancy_grid_cdr",
    "decode_gridmap",
    "decode_pose",
    "decode_status",
    "decode_tile",
    "detect_format",
    "encode_cloud_cdr",
    "encode_cloud_msgpack",
    "encode_costmap_filter_info_cdr",
    "encode_grid_map_cdr",
    "encode_gridmap",
    "encode_message",
    "encode_occupancy_grid_cdr",
    "encode_odometry_cdr",
    "encode_pose_cdr",
    "encode_pose_msgpack",
    "encode_speed_mask_cdr",
    "encode_status",
    "encode_tile",
    "encode_tiles",
    "gridmap_arrays",
    "pack_points",
    "read_points",
    "speed_mask",
    "warm_up_cdr",
]
