"""`pmech bag recover` keeps every intact chunk, also those after a damaged one (a flipped
byte, a zeroed block) and before a cut; checked against the sample bag's own chunk index."""

import subprocess
import sys

import pytest
from mcap.reader import make_reader

from mcap.records import Message

from pmech_ros.bag.salvage import chunk_records, salvage
from tests.conftest import ROOT

SAMPLE = next((ROOT / "bags" / "paper_sample").glob("*.mcap"))


def chunks():
    with open(SAMPLE, "rb") as fh:
        s = make_reader(fh).get_summary()
    return sorted(s.chunk_indexes, key=lambda c: c.chunk_start_offset), \
        sum(s.statistics.channel_message_counts.values())


def messages_in(data, ci):
    """How many messages the chunk at index entry ``ci`` holds (from its intact bytes; the
    index's length counts the record's opcode and length prefix, 9 bytes)."""
    body = data[ci.chunk_start_offset + 9:ci.chunk_start_offset + ci.chunk_length]
    return sum(isinstance(r, Message) for r in chunk_records(body))


def test_the_intact_file_is_kept_whole():
    data = SAMPLE.read_bytes()
    s = salvage(data)
    index, total = chunks()
    assert len(s.messages) == total and s.chunks_kept == len(index)
    assert not s.damaged and not s.cut and s.orphans == 0


@pytest.mark.parametrize("which", ["first", "middle", "last"])
@pytest.mark.parametrize("damage", ["flip", "zeros"])
def test_a_damaged_chunk_loses_only_itself(which, damage):
    data = bytearray(SAMPLE.read_bytes())
    index, total = chunks()
    assert len(index) >= 5
    ci = index[{"first": 0, "middle": len(index) // 2, "last": -1}[which]]
    lost = messages_in(bytes(data), ci)
    at = ci.chunk_start_offset + ci.chunk_length // 2  # inside the compressed data
    if damage == "flip":
        data[at] ^= 0xFF
    else:
        data[at:at + 64] = bytes(64)
    s = salvage(bytes(data))
    assert len(s.messages) == total - lost, (len(s.messages), total, lost)
    assert s.chunks_kept == len(index) - 1 and len(s.damaged) == 1
    # the damage is found at the chunk it hit
    assert s.damaged[0][0] == ci.chunk_start_offset


def test_a_cut_file_keeps_every_chunk_before_the_cut():
    data = SAMPLE.read_bytes()
    index, _ = chunks()
    ci = index[len(index) // 2]
    cut = data[:ci.chunk_start_offset + ci.chunk_length // 2]
    expected = sum(messages_in(data, c) for c in index if
                   c.chunk_start_offset + c.chunk_length <= len(cut))
    s = salvage(cut)
    assert s.cut and len(s.messages) == expected


def test_the_command_says_what_it_skipped(tmp_path):
    data = bytearray(SAMPLE.read_bytes())
    index, total = chunks()
    ci = index[len(index) // 2]
    data[ci.chunk_start_offset + ci.chunk_length // 2] ^= 0xFF
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    r = subprocess.run([sys.executable, "-m", "pmech_ros.cli.main", "bag", "recover", str(bad),
                        "-o", str(tmp_path / "fixed")], capture_output=True, text=True,
                       cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "1 damaged record(s) skipped" in r.stdout
    kept = int(r.stdout.split("recovered ")[1].split()[0])
    assert kept == total - messages_in(bytes(SAMPLE.read_bytes()), ci)
    assert (tmp_path / "fixed" / "metadata.yaml").exists()
