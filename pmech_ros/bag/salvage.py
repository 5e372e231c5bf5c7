"""What can be saved of a damaged MCAP file: every intact chunk, also after a damaged one.

A crash cuts a recording (the last chunk incomplete, no summary); a bad disk or copy flips
bytes (one chunk fails its CRC or its decompression, the rest is intact). A stream reader
stops at the first bad record and loses everything after it; this one checks each top-level
record by its length, opcode, parse and CRC, and after a damaged one finds the next chunk
that parses and passes its CRC. Channels and schemas come from the intact chunks and, if it
survived, the summary section (so a chunk's messages are kept even when the chunk that first
defined their channel is the damaged one). No rclpy.
"""

from __future__ import annotations

import io
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import breakup_chunk

MAGIC = b"\x89MCAP0\r\n"
_U64 = struct.Struct("<Q")
_KNOWN = {int(o) for o in Opcode}


@dataclass
class Salvage:
    """The outcome: messages in file order, the channels and schemas they need, and counts."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    chunks_kept: int = 0
    damaged: list[tuple[int, str]] = field(default_factory=list)  # (byte offset, why)
    cut: bool = False  # ended inside a record (a crash)
    orphans: int = 0  # messages whose channel was defined nowhere intact


def chunk_records(body: bytes) -> list[object]:
    """The records of a chunk record's body; ValueError (and kin) if damaged."""
    chunk = Chunk.read(ReadDataStream(io.BytesIO(body)))
    return breakup_chunk(chunk, validate_crc=True)


def _summary(data: bytes, out: Salvage) -> None:
    try:
        summary = make_reader(io.BytesIO(data)).get_summary()
    except Exception:  # noqa: BLE001 - no or a damaged summary: the chunks must do
        return
    if summary is not None:
        out.schemas.update(summary.schemas)
        out.channels.update(summary.channels)


def _next_chunk(data: bytes, start: int) -> int | None:
    """Offset of the next chunk record after ``start`` that parses and passes its CRC."""
    pos = data.find(bytes([Opcode.CHUNK]), start)
    while pos >= 0 and pos + 9 <= len(data):
        (length,) = _U64.unpack_from(data, pos + 1)
        if pos + 9 + length <= len(data):
            try:
                chunk_records(data[pos + 9:pos + 9 + length])
                return pos
            except Exception:  # noqa: BLE001 - not a chunk, or a damaged one: look further
                pass
        pos = data.find(bytes([Opcode.CHUNK]), pos + 1)
    return None


def _records(data: bytes, out: Salvage) -> Iterator[object]:
    pos = len(MAGIC)
    while pos + 9 <= len(data):
        op = data[pos]
        (length,) = _U64.unpack_from(data, pos + 1)
        end = pos + 9 + length
        if op in _KNOWN and end <= len(data):
            body = data[pos + 9:end]
            try:
                if op == Opcode.CHUNK:
                    recs = chunk_records(body)
                    out.chunks_kept += 1
                    yield from recs
                elif op == Opcode.SCHEMA:
                    yield Schema.read(ReadDataStream(io.BytesIO(body)))
                elif op == Opcode.CHANNEL:
                    yield Channel.read(ReadDataStream(io.BytesIO(body)))
                elif op == Opcode.MESSAGE:
                    yield Message.read(ReadDataStream(io.BytesIO(body)), length)
                elif op == Opcode.DATA_END:
                    return  # the summary follows: read separately
                pos = end
                continue
            except Exception as e:  # noqa: BLE001 - damaged: resynchronise below
                why = f"{Opcode(op).name.lower()} record damaged ({type(e).__name__})"
        elif end > len(data) and op in _KNOWN:
            out.cut = True
            return
        else:
            why = f"unknown opcode 0x{op:02x}"
        out.damaged.append((pos, why))
        nxt = _next_chunk(data, pos + 1)
        if nxt is None:
            return
        pos = nxt


def salvage(data: bytes) -> Salvage:
    """Everything intact in the bytes of one MCAP file (ValueError if it is not MCAP)."""
    if not data.startswith(MAGIC):
        raise ValueError("not an MCAP file")
    out = Salvage()
    _summary(data, out)
    for rec in _records(data, out):
        if isinstance(rec, Schema):
            out.schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            out.channels[rec.id] = rec
        elif isinstance(rec, Message):
            out.messages.append(rec)
    known = [m for m in out.messages if m.channel_id in out.channels
             and out.channels[m.channel_id].schema_id in out.schemas]
    out.orphans = len(out.messages) - len(known)
    out.messages = known
    return out
