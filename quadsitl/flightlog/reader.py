"""Reading flight logs back, including files cut short by a killed process.

A cleanly closed file is read through its index (mcap's SeekingReader). A file without a
summary — the recorder was killed, or the log was downloaded while still being written — is
read linearly (mcap's StreamReader) up to its last complete record: the recorder closes a
chunk at least every second, so at most about a second is missing. ``truncated`` says which.
"""
from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass, field

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

MCAP_MAGIC = b"\x89MCAP0\r\n"


class LogReadError(Exception):
    """Not an MCAP file, or not readable at all."""


@dataclass
class LogMessage:
    topic: str
    log_time_ns: int
    data: bytes

    def json(self) -> dict:
        return json.loads(self.data)


@dataclass
class LogContents:
    path: str
    truncated: bool
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    messages: list[LogMessage] = field(default_factory=list)

    def topics(self) -> set[str]:
        return {m.topic for m in self.messages}

    def by_topic(self, topic: str) -> list[LogMessage]:
        return [m for m in self.messages if m.topic == topic]

    def decoded(self, topic: str) -> list[tuple[int, dict]]:
        return [(m.log_time_ns, m.json()) for m in self.messages if m.topic == topic]


def check_magic(path: str) -> None:
    try:
        with open(path, "rb") as f:
            head = f.read(len(MCAP_MAGIC))
    except OSError as exc:
        raise LogReadError(f"{path}: {exc.strerror or exc}") from None
    if head != MCAP_MAGIC:
        raise LogReadError(f"{path}: not an MCAP file (it does not start with the MCAP magic)")


def read_log(path: str) -> LogContents:
    """Every message of the file in log-time order (file order for a truncated file, which
    the recorder writes in time order), with the file's metadata records."""
    check_magic(path)
    try:
        return _read_indexed(path)
    except (McapError, ValueError, OSError, EOFError, StopIteration, AssertionError, KeyError):
        return _read_linear(path)


def _read_indexed(path: str) -> LogContents:
    out = LogContents(path, truncated=False)
    with open(path, "rb") as f:
        reader = make_reader(f)
        if reader.get_summary() is None:
            raise McapError("no summary")
        for _schema, channel, msg in reader.iter_messages(log_time_order=True):
            out.messages.append(LogMessage(channel.topic, msg.log_time, msg.data))
        for md in reader.iter_metadata():
            out.metadata[md.name] = dict(md.metadata)
    return out


def _read_linear(path: str) -> LogContents:
    out = LogContents(path, truncated=True)
    channels: dict[int, Channel] = {}
    with open(path, "rb") as f:
        records = StreamReader(f, skip_magic=False).records
        for record in _until_torn(records):
            if isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                ch = channels.get(record.channel_id)
                if ch is not None:
                    out.messages.append(LogMessage(ch.topic, record.log_time, record.data))
            elif isinstance(record, Metadata):
                out.metadata[record.name] = dict(record.metadata)
            elif isinstance(record, Schema):
                pass
    return out


def _until_torn(records) -> Iterator:
    """The records up to the first one that cannot be read (a chunk cut short, a bad header)."""
    while True:
        try:
            record = next(records)
        except StopIteration:
            return
        except Exception:  # noqa: BLE001 — mcap, zstd and struct raise assorted types here
            return
        yield record
