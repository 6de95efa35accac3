"""The Zenoh encodings the service sets on what it sends."""

import zenoh

from slopemap import wire

MSGPACK_ENCODING = zenoh.Encoding(wire.ENCODING_MSGPACK)
CDR_ENCODING = zenoh.Encoding(wire.ENCODING_CDR)
