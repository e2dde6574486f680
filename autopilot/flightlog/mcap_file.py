"""One MCAP flight log being written — synchronous and clock-free (the caller passes times).

Channels are registered on first use (their schema and channel records go into the chunk that
first needs them, so a file cut short still carries the definitions of what it holds). Chunks
are closed and written out when the caller's wall clock says ``flush_period_s`` have passed,
so a killed process loses at most that much; ``finish`` writes the summary and index.

Why not mcap's Writer: it builds every message through a dataclass and five small writes
(≈ 6 µs a message in pure Python), and the writer thread shares the interpreter with the
control loop. Here a message is one struct.pack and a few list appends into the chunk, and a
chunk's message index per channel one pack; the rarer records (schemas, channels, chunks,
chunk indexes, summary, footer) are mcap's own record classes. mcap's readers check the
result (tests/autopilot/flightlog/test_mcap_file.py).
"""
from __future__ import annotations

import struct
import zlib
from typing import BinaryIO

import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Metadata,
                          MetadataIndex, Schema, Statistics, SummaryOffset)

from quadsitl.flightlog import topics

PROFILE = ""                       # plain JSON-schema MCAP, no ROS profile
LIBRARY = "quadsitl.flightlog"
MAGIC = b"\x89MCAP0\r\n"
COMPRESSIONS = ("zstd", "lz4", "none")
# A message record: opcode, content length, channel id, sequence, log time, publish time.
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE_FIXED = _MESSAGE_HEAD.size - 9     # content bytes before the data


def _message_index(channel_id: int, records: list[tuple[int, int]]) -> bytes:
    """A MESSAGE_INDEX record: the channel's (log time, offset in the chunk) pairs."""
    n = len(records)
    flat = [v for pair in records for v in pair]
    return struct.pack(f"<BQHI{2 * n}Q", Opcode.MESSAGE_INDEX, 6 + 16 * n, channel_id, 16 * n,
                       *flat)


def _compressor(name: str):
    if name == "zstd":
        # Level 1: on flight-log chunks 1.6× faster than the default 3, and smaller (JSON rows).
        return zstandard.ZstdCompressor(level=1).compress
    if name == "lz4":
        import lz4.frame   # mcap's own dependency; loaded only when asked for
        return lz4.frame.compress
    return None


class LogFile:
    def __init__(self, stream: BinaryIO, *, wall_s: float, flush_period_s: float = 1.0,
                 chunk_size: int = 1 << 20, compression: str = "zstd"):
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {sorted(COMPRESSIONS)}")
        if not flush_period_s > 0.0:
            raise ValueError("flush_period_s must be > 0")
        self._stream = stream
        self._pos = 0                       # bytes handed to the stream
        self._compression = "" if compression == "none" else compression
        self._compress = _compressor(compression)
        self._chunk_size = chunk_size
        self._schemas: dict[str, Schema] = {}       # by title
        self._channels: dict[str, int] = {}         # topic → channel id
        self._channel_records: list[Channel] = []
        self._counts: dict[int, int] = {}           # channel id → messages, all chunks
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._first_t_ns: int | None = None
        # The open chunk: its records' bytes, their length, each channel's (time, offset)s.
        self._parts: list[bytes] = []
        self._chunk_len = 0
        self._index: dict[int, list[tuple[int, int]]] = {}
        self._chunk_start_ns = 0
        self._last_t_ns = 0
        self._last_flush_wall_s = wall_s
        self.flush_period_s = flush_period_s
        self.messages = 0
        self.time_regressions = 0   # messages stamped earlier than one before (then clamped)
        self.finished = False
        b = RecordBuilder()
        b.write(MAGIC)
        Header(profile=PROFILE, library=LIBRARY).write(b)
        self._out(b.end())

    def _out(self, data: bytes) -> None:
        self._stream.write(data)
        self._pos += len(data)

    def _into_chunk(self, record) -> None:
        b = RecordBuilder()
        record.write(b)
        data = b.end()
        self._parts.append(data)
        self._chunk_len += len(data)

    def _channel(self, topic: str) -> int:
        schema_def = topics.schema_for(topic)
        name = schema_def["title"]
        schema = self._schemas.get(name)
        if schema is None:
            schema = Schema(id=len(self._schemas) + 1, name=name, encoding="jsonschema",
                            data=topics.schema_bytes(schema_def))
            self._schemas[name] = schema
            self._into_chunk(schema)
        channel = Channel(id=len(self._channel_records) + 1, topic=topic,
                          message_encoding="json", metadata={}, schema_id=schema.id)
        self._channel_records.append(channel)
        self._channels[topic] = channel.id
        self._counts[channel.id] = 0
        self._into_chunk(channel)
        return channel.id

    def write(self, topic: str, t_ns: int, data: bytes) -> None:
        # Log time must not run backwards within a file (readers assume it, Foxglove too).
        if t_ns < self._last_t_ns:
            self.time_regressions += 1
            t_ns = self._last_t_ns
        self._last_t_ns = t_ns
        cid = self._channels.get(topic)
        if cid is None:
            cid = self._channel(topic)
        index = self._index.get(cid)
        if index is None:
            if not self._index:                 # the chunk's first message
                self._chunk_start_ns = t_ns
                if self._first_t_ns is None:
                    self._first_t_ns = t_ns
            index = self._index[cid] = []
        index.append((t_ns, self._chunk_len))
        parts = self._parts
        parts.append(_MESSAGE_HEAD.pack(Opcode.MESSAGE, _MESSAGE_FIXED + len(data), cid, 0,
                                        t_ns, t_ns))
        parts.append(data)
        self._chunk_len += _MESSAGE_HEAD.size + len(data)
        self._counts[cid] += 1
        self.messages += 1
        if self._chunk_len > self._chunk_size:
            self._finish_chunk()

    def _finish_chunk(self) -> None:
        if not self._index:          # schema or channel records alone wait for a message
            return
        data = b"".join(self._parts)
        packed = self._compress(data) if self._compress is not None else data
        b = RecordBuilder()
        Chunk(compression=self._compression, data=packed, message_start_time=self._chunk_start_ns,
              message_end_time=self._last_t_ns, uncompressed_crc=zlib.crc32(data),
              uncompressed_size=len(data)).write(b)
        chunk_length = b.count
        offsets = {}
        for cid, records in self._index.items():
            offsets[cid] = self._pos + b.count
            b.write(_message_index(cid, records))
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=self._chunk_start_ns, message_end_time=self._last_t_ns,
            chunk_start_offset=self._pos, chunk_length=chunk_length,
            message_index_offsets=offsets, message_index_length=b.count - chunk_length,
            compression=self._compression, compressed_size=len(packed),
            uncompressed_size=len(data)))
        self._parts = []
        self._chunk_len = 0
        self._index = {}
        self._out(b.end())

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        b = RecordBuilder()
        Metadata(name=name, metadata={str(k): str(v) for k, v in data.items()}).write(b)
        self._metadata_indexes.append(MetadataIndex(offset=self._pos, length=b.count,
                                                    name=name))
        self._out(b.end())

    def flush_due(self, wall_s: float) -> bool:
        return wall_s - self._last_flush_wall_s >= self.flush_period_s

    def flush(self, wall_s: float) -> None:
        """Close the chunk in progress and hand everything to the OS (no fsync: surviving a
        killed process needs only the kernel's page cache; a power cut is another matter)."""
        self._last_flush_wall_s = wall_s
        self._finish_chunk()
        self._stream.flush()

    def maybe_flush(self, wall_s: float) -> bool:
        if self.flush_due(wall_s):
            self.flush(wall_s)
            return True
        return False

    def finish(self) -> None:
        """Summary, index, footer; closes the stream."""
        if self.finished:
            return
        self.finished = True
        try:
            self._finish_chunk()
            b = RecordBuilder()
            DataEnd(data_section_crc=0).write(b)
            self._out(b.end())
            self._stream.write(self._summary())
            self._stream.flush()
        finally:
            self._stream.close()

    def _summary(self) -> bytes:
        """Summary section, summary offsets, footer and the closing magic."""
        start = self._pos
        b = RecordBuilder()
        offsets = []
        stats = Statistics(
            message_count=self.messages, schema_count=len(self._schemas),
            channel_count=len(self._channel_records), attachment_count=0,
            metadata_count=len(self._metadata_indexes), chunk_count=len(self._chunk_indexes),
            message_start_time=self._first_t_ns or 0, message_end_time=self._last_t_ns,
            channel_message_counts={c: n for c, n in self._counts.items() if n})
        groups = ((Opcode.SCHEMA, list(self._schemas.values())),
                  (Opcode.CHANNEL, self._channel_records), (Opcode.STATISTICS, [stats]),
                  (Opcode.CHUNK_INDEX, self._chunk_indexes),
                  (Opcode.METADATA_INDEX, self._metadata_indexes))
        for opcode, records in groups:
            group_start = b.count
            for r in records:
                r.write(b)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=start + group_start,
                                         group_length=b.count - group_start))
        offset_start = start + b.count
        for o in offsets:
            o.write(b)
        summary = b.end()
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, start, offset_start),
                         zlib.crc32(summary))
        b = RecordBuilder()
        Footer(summary_start=start, summary_offset_start=offset_start, summary_crc=crc).write(b)
        b.write(MAGIC)
        return summary + b.end()

    def abandon(self) -> None:
        """Close without writing more (after a write error): what is on disk stays readable
        up to its last complete chunk."""
        self.finished = True
        try:
            self._stream.close()
        except OSError:
            pass
