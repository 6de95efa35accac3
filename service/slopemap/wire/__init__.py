"""The wire contract: message models, msgpack and ROS 2 CDR codecs, strict decoding.

See ``schemas/README.md`` for the messages, their units and conventions, and ``docs/design.md``,
sections "Keys" and "Messages".

Every codec's name says its message and format: ``encode_<message>_msgpack`` and
``decode_<message>_msgpack``, ``encode_<message>_cdr`` and ``decode_<message>_cdr``; only the
input decoders, :func:`decode_cloud` and :func:`decode_pose`, take either format (told apart by
:func:`detect_format`).
"""

from slopemap.wire.cdr import (
    decode_grid_map_cdr,
    decode_occupancy_grid_cdr,
    encode_cloud_cdr,
    encode_points_cdr,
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
    decode_grid_map_msgpack,
    decode_status_msgpack,
    decode_tile_msgpack,
    encode_cloud_msgpack,
    encode_grid_map_msgpack,
    encode_message_msgpack,
    encode_pose_msgpack,
    encode_status_msgpack,
    encode_tile_msgpack,
    encode_tiles_msgpack,
    grid_map_arrays,
    header,
    map_summary,
)
from slopemap.wire.pointcloud import PointLayout, pack_points, read_points

__all__ = [
    "Cloud",
    "DecodeLimits",
    "ENCODING_CDR",
    "ENCODING_MSGPACK",
    "FORMAT_CDR",
    "FORMAT_MSGPACK",
    "GridMap",
    "GroundCloud",
    "PointLayout",
    "PoseMessage",
    "Status",
    "Tile",
    "WireError",
    "decode_cloud",
    "decode_grid_map_cdr",
    "decode_grid_map_msgpack",
    "decode_occupancy_grid_cdr",
    "decode_pose",
    "decode_status_msgpack",
    "decode_tile_msgpack",
    "detect_format",
    "encode_cloud_cdr",
    "encode_points_cdr",
    "encode_cloud_msgpack",
    "encode_costmap_filter_info_cdr",
    "encode_grid_map_cdr",
    "encode_grid_map_msgpack",
    "encode_message_msgpack",
    "encode_occupancy_grid_cdr",
    "encode_odometry_cdr",
    "encode_pose_cdr",
    "encode_pose_msgpack",
    "encode_speed_mask_cdr",
    "encode_status_msgpack",
    "encode_tile_msgpack",
    "encode_tiles_msgpack",
    "grid_map_arrays",
    "header",
    "json_safe",
    "map_summary",
    "pack_points",
    "peek_stamp_ns",
    "read_points",
    "speed_mask",
    "warm_up_cdr",
]
