"""MCAP chunk CRCs: the bag writer writes them, opening a bag checks them, and a damaged chunk is
refused in one line that names it and the messages it holds."""

from __future__ import annotations

import struct

import pytest

from slopemap import cli
from slopemap.bag import BagError, open_bag
from slopemap.bag.mcap_check import OP_CHUNK, RECORD_HEAD_BYTES, scan
from slopemap_lab.sim import LidarOptions, get_scene
from slopemap_lab.sim.bag import write_drive_bag
from slopemap_lab.sim.drive import drive


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    """A small drive bag (berms, 0.6 s: clouds on /points_ground, poses on /odom), its MCAP file."""
    frames = list(drive(get_scene("berms"), seconds=0.6, lidar=LidarOptions(rings=8, azimuth_step_deg=4.0), seed=1))
    path = tmp_path_factory.mktemp("bags") / "drive"
    write_drive_bag(path, frames, storage="mcap")
    return path


def first_chunk(data: bytes) -> tuple[int, int]:
    """``(offset, length)`` bytes of the first chunk record of an MCAP file."""
    at = 8
    while True:
        opcode, length = struct.unpack_from("<BQ", data, at)
        if opcode == OP_CHUNK:
            return at, RECORD_HEAD_BYTES + length
        at += RECORD_HEAD_BYTES + length


def damaged_copy(bag, tmp_path, flips: int = 200):
    """A copy of ``bag`` with ``flips`` bytes inverted in the second half of its first chunk's records."""
    out = tmp_path / "damaged"
    out.mkdir()
    for f in bag.iterdir():
        (out / f.name.replace("drive", "damaged")).write_bytes(f.read_bytes())
    meta = out / "metadata.yaml"
    meta.write_text(meta.read_text().replace("drive.mcap", "damaged.mcap"))
    mcap = out / "damaged.mcap"
    data = bytearray(mcap.read_bytes())
    at, length = first_chunk(bytes(data))
    for k in range(flips):
        data[at + length // 2 + k * (length // 2 - 1) // flips] ^= 0xFF
    mcap.write_bytes(bytes(data))
    return out


def test_the_bag_writer_writes_a_crc_for_every_chunk(bag):
    with (bag / "drive.mcap").open("rb") as stream:
        found = scan(stream)
    assert found.chunks >= 1 and found.unchecked == 0 and found.damaged == () and found.broken is None


def test_a_bag_with_flipped_bytes_in_a_chunk_is_refused_naming_the_chunk_and_its_messages(bag, tmp_path):
    with pytest.raises(BagError) as exc:
        open_bag(damaged_copy(bag, tmp_path))
    text = str(exc.value)
    assert "damaged.mcap: chunk 1 of" in text and "is damaged (CRC mismatch)" in text, text
    assert "/points_ground" in text and "log time" in text and "\n" not in text, text


def test_replay_of_a_damaged_bag_exits_non_zero_with_the_line_naming_the_damage(bag, tmp_path, capsys):
    code = cli.main(["replay", str(damaged_copy(bag, tmp_path)), "--out", str(tmp_path / "out"), "-q"])
    err = capsys.readouterr().err
    assert code != 0
    assert err.startswith("slopemap replay: ") and "chunk 1 of" in err and "CRC mismatch" in err, err
    assert not (tmp_path / "out" / "map.png").exists()


def test_an_undamaged_bag_still_replays(bag, tmp_path, capsys):
    code = cli.main(["replay", str(bag), "--out", str(tmp_path / "out"), "-q"])
    assert code == 0, capsys.readouterr().err
    assert (tmp_path / "out" / "map.png").exists()
