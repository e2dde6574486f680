"""autopilot.flightlog.mcap_file writes MCAP by hand on its hot path: mcap's own readers, with
their CRC checks, must read back every message, the summary and each chunk's message index."""
from __future__ import annotations

import io
import struct

import pytest
import zstandard
from mcap.reader import NonSeekingReader, SeekingReader
from mcap.records import Chunk, MessageIndex
from mcap.stream_reader import StreamReader

from autopilot.flightlog.mcap_file import LogFile
from quadsitl.flightlog import topics
from quadsitl.flightlog.reader import read_log


class KeptBytes(io.BytesIO):
    def close(self):   # the file closes its stream; keep the bytes for the readers
        pass


def written(chunk_size=3000, compression="zstd"):
    """A file of 2 channels over several chunks (size-closed and flushed), a metadata record
    and one message stamped before its predecessor; (bytes, [(topic, t_ns, data)])."""
    s = KeptBytes()
    f = LogFile(s, wall_s=0.0, chunk_size=chunk_size, compression=compression)
    f.add_metadata("quadsitl", {"sysid": 3})
    sent = []
    for i in range(600):
        t_ns = 1_000_000 * (i + 1)
        f.write(topics.ESTIMATOR_STATE, t_ns, b'{"i":%d}' % i)
        sent.append((topics.ESTIMATOR_STATE, t_ns, b'{"i":%d}' % i))
        if i % 4 == 0:
            f.write(topics.EVENTS, t_ns, b'{"e":%d}' % i)
            sent.append((topics.EVENTS, t_ns, b'{"e":%d}' % i))
        if i == 300:   # late: written at the latest time so far, counted
            f.write(topics.EVENTS, 5, b'{"late":1}')
            sent.append((topics.EVENTS, t_ns, b'{"late":1}'))
        if i % 150 == 149:
            f.flush(float(i))
    assert f.time_regressions == 1
    f.finish()
    return s.getvalue(), sent


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_mcaps_seeking_and_linear_readers_read_back_every_message_in_order(compression):
    data, sent = written(compression=compression)
    r = SeekingReader(io.BytesIO(data), validate_crcs=True)
    got = [(ch.topic, m.log_time, m.data) for _, ch, m in r.iter_messages(log_time_order=False)]
    assert got == sent
    linear = [(ch.topic, m.log_time, m.data) for _, ch, m in
              NonSeekingReader(io.BytesIO(data), validate_crcs=True).iter_messages()]
    assert linear == sent
    [meta] = list(r.iter_metadata())
    assert (meta.name, meta.metadata) == ("quadsitl", {"sysid": "3"})


def test_the_summary_counts_and_the_chunk_indexes_agree_with_the_messages():
    data, sent = written()
    summary = SeekingReader(io.BytesIO(data), validate_crcs=True).get_summary()
    st = summary.statistics
    assert st.message_count == len(sent) and st.chunk_count == len(summary.chunk_indexes) > 4
    by_topic = {ch.topic: cid for cid, ch in summary.channels.items()}
    assert st.channel_message_counts == {
        by_topic[t]: sum(1 for s in sent if s[0] == t) for t in by_topic}
    assert (st.message_start_time, st.message_end_time) == (sent[0][1], sent[-1][1])
    assert {s.name for s in summary.schemas.values()} == {
        topics.schema_for(t)["title"] for t in by_topic}
    for ci in summary.chunk_indexes:
        record = data[ci.chunk_start_offset:ci.chunk_start_offset + ci.chunk_length]
        assert record[0] == 0x06 and struct.unpack_from("<Q", record, 1)[0] == ci.chunk_length - 9
    starts = [ci.message_start_time for ci in summary.chunk_indexes]
    assert starts == sorted(starts)


def test_each_message_index_points_at_its_channels_messages_in_the_chunk():
    data, _ = written()
    records = list(StreamReader(io.BytesIO(data), skip_magic=False, emit_chunks=True,
                                validate_crcs=True).records)
    checked = 0
    for k, rec in enumerate(records):
        if not isinstance(rec, Chunk):
            continue
        raw = zstandard.ZstdDecompressor().decompress(rec.data,
                                                      max_output_size=rec.uncompressed_size)
        indexes = []
        for nxt in records[k + 1:]:
            if not isinstance(nxt, MessageIndex):
                break
            indexes.append(nxt)
        assert indexes, "a chunk is followed by its message indexes"
        for mi in indexes:
            for t_ns, offset in mi.records:
                opcode, _length, channel_id, _seq, log_time = struct.unpack_from("<BQHIQ", raw,
                                                                                 offset)
                assert (opcode, channel_id, log_time) == (0x05, mi.channel_id, t_ns)
                checked += 1
    assert checked > 700


def test_a_file_cut_short_is_read_up_to_its_last_flushed_chunk(tmp_path):
    s = KeptBytes()
    f = LogFile(s, wall_s=0.0)
    for i in range(100):
        f.write(topics.ESTIMATOR_STATE, 1000 * (i + 1), b"{}")
    f.flush(1.0)
    f.write(topics.ESTIMATOR_STATE, 10**9, b"{}")   # in the open chunk: lost with the process
    path = tmp_path / "cut.mcap"
    path.write_bytes(s.getvalue())
    log = read_log(str(path))
    assert log.truncated
    assert [m.log_time_ns for m in log.messages] == [1000 * (i + 1) for i in range(100)]


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="compression"):
        LogFile(KeptBytes(), wall_s=0.0, compression="gzip")
    with pytest.raises(ValueError, match="flush_period_s"):
        LogFile(KeptBytes(), wall_s=0.0, flush_period_s=0.0)
