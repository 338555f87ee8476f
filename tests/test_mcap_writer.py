"""runlog.mcap_writer.ChunkWriter against mcap's own writer: the same calls give the same file,
byte for byte, and mcap's reader reads back every message."""

from __future__ import annotations

import io

from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from runlog.mcap_writer import ChunkWriter

# one call each: ("schema",), ("channel", schema index), ("message", channel index, dt, size), ("metadata",)
_calls = st.lists(st.one_of(
    st.tuples(st.just("schema")),
    st.tuples(st.just("channel"), st.integers(0, 5)),
    st.tuples(st.just("message"), st.integers(0, 7), st.integers(-2000, 100_000), st.integers(0, 300)),
    st.tuples(st.just("metadata"), st.integers(0, 3)),
), max_size=400)


def _play(writer, calls) -> list[tuple[int, int, bytes, int, int]]:
    """Make the calls on ``writer``; returns the messages written (topic index, log time, data,
    publish time, sequence)."""
    writer.start(profile="wmr-hil", library="test")
    schemas, channels, sent = [], [], []
    t = 1_000_000
    for n, call in enumerate(calls):
        if call[0] == "schema":
            schemas.append(writer.register_schema(f"S{len(schemas)}", "jsonschema", b'{"n":%d}' % len(schemas)))
        elif call[0] == "channel":
            sid = schemas[call[1] % len(schemas)] if schemas else 0
            channels.append(writer.register_channel(f"/t{len(channels)}", "json", sid, {"producer": "p"}))
        elif call[0] == "metadata":
            writer.add_metadata(f"m{call[1]}", {"k": str(n)})
        elif channels:
            t = max(0, t + call[2])  # log times go back now and then, as a plant's delayed frames do
            cid = channels[call[1] % len(channels)]
            data = bytes((n + i) % 251 for i in range(call[3]))
            writer.add_message(cid, t, data, t + 7, n)
            sent.append((cid, t, data, t + 7, n))
    writer.finish()
    return sent


@settings(max_examples=60, deadline=None)
@given(calls=_calls, chunk_size=st.sampled_from([64, 1024, 8192, 1 << 20]))
def test_same_bytes_as_mcap_writer(calls, chunk_size):
    ours, theirs = io.BytesIO(), io.BytesIO()
    _play(ChunkWriter(ours, chunk_size=chunk_size, level=3), calls)
    _play(Writer(theirs, chunk_size=chunk_size, compression=CompressionType.ZSTD), calls)
    assert ours.getvalue() == theirs.getvalue()


@settings(max_examples=30, deadline=None)
@given(calls=_calls)
def test_mcap_reader_reads_every_message_back(calls):
    buf = io.BytesIO()
    sent = _play(ChunkWriter(buf, chunk_size=2048, level=1), calls)
    buf.seek(0)
    reader = make_reader(buf)
    got = [(c.id, m.log_time, m.data, m.publish_time, m.sequence)
           for _, c, m in reader.iter_messages(log_time_order=False)]
    assert got == sent
    stats = reader.get_summary().statistics
    assert stats.message_count == len(sent)
    assert stats.metadata_count == sum(1 for c in calls if c[0] == "metadata")
    if sent:
        assert (stats.message_start_time, stats.message_end_time) == (min(s[1] for s in sent), max(s[1] for s in sent))
