"""The core stays pure: importing it pulls in numpy and OpenCV, never the shell's libraries."""

import subprocess
import sys


def test_core_imports_no_transport_codec_or_config_library():
    code = ("import sys, slopemap.core, slopemap.core.tiles; "
            "bad = [m for m in ('zenoh', 'msgpack', 'pydantic', 'rosbags', 'psutil')"
            " if m in sys.modules]; print(','.join(bad))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "", f"slopemap.core imported {out}"
