"""flexfollow._mcap.BulkWriter writes the file the mcap package's Writer writes."""

from __future__ import annotations

import io

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from flexfollow import _mcap
from flexfollow._mcap import BulkWriter, Stream


def _case(rng: np.random.Generator, n_streams: int, n_blocks: int) -> list:
    """Blocks of (times, [(channel, data (N, size), keep (N,))])."""
    sizes = rng.integers(0, 200, n_streams)
    blocks = []
    t = int(rng.integers(0, 2**40))
    for _ in range(n_blocks):
        n = int(rng.integers(0, 60))
        times = t + np.cumsum(rng.integers(0, 10**8, n)).astype(np.int64)
        t = int(times[-1]) if n else t
        streams = []
        for c in range(n_streams):
            data = rng.integers(0, 256, (n, int(sizes[c])), dtype=np.uint8)
            kind = rng.integers(0, 3)
            keep = (
                np.ones(n, bool) if kind == 0 else
                rng.random(n) < 0.5 if kind == 1 else
                np.zeros(n, bool)
            )  # fmt: skip
            streams.append((c + 1, data, keep))
        blocks.append((times, streams))
    return blocks


def _header(w: Writer | BulkWriter, n_streams: int) -> None:
    """The same file start for both writers: schemas, metadata, channels."""
    w.start(profile="ros2", library="test/1")
    s1 = w.register_schema("a/msg/A", "ros2msg", b"float64 x")
    w.register_schema("b/msg/B", "ros2msg", b"")
    w.add_metadata("meta", {"k": "v", "ü": "ß"})
    for c in range(n_streams):
        w.register_channel(f"/t{c}", "cdr", s1)


def _reference(blocks: list, chunk_size: int, n_streams: int) -> bytes:
    f = io.BytesIO()
    w = Writer(f, chunk_size=chunk_size, compression=CompressionType.ZSTD)
    _header(w, n_streams)
    for times, streams in blocks:
        for j, ns in enumerate(times.tolist()):
            for channel, data, keep in streams:
                if keep[j]:
                    w.add_message(channel, ns, data[j].tobytes(), ns)
    w.finish()
    return f.getvalue()


def _bulk(blocks: list, chunk_size: int, n_streams: int) -> bytes:
    f = io.BytesIO()
    w = BulkWriter(f, chunk_size=chunk_size)
    _header(w, n_streams)
    for times, streams in blocks:
        w.add_block(times, [Stream(c, d, k) for c, d, k in streams])
    w.finish()
    return f.getvalue()


@pytest.mark.parametrize("seed", range(40))
def test_same_bytes_as_the_reference_writer(seed: int, monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(seed)
    if seed % 3 == 0:  # rows built a few at a time
        monkeypatch.setattr(_mcap, "_ROWS_BYTES", int(rng.integers(1, 3000)))
    n_streams = int(rng.choice([1, 2, 5, 70]))  # 70: more streams than bits in an int64
    blocks = _case(rng, n_streams, int(rng.integers(0, 6)))
    # tiny chunks cut inside a time step, inside the schema records, or never
    chunk_size = int(rng.choice([1, 50, 700, 5000, 4 * 1024 * 1024]))
    ref = _reference(blocks, chunk_size, n_streams)
    got = _bulk(blocks, chunk_size, n_streams)
    assert got == ref


def test_the_file_reads_back() -> None:
    rng = np.random.default_rng(7)
    blocks = _case(rng, 3, 4)
    data = _bulk(blocks, 2000, 3)
    reader = make_reader(io.BytesIO(data))
    summary = reader.get_summary()
    assert summary is not None
    expected = [
        (channel, ns, d[j].tobytes())
        for times, streams in blocks
        for j, ns in enumerate(times.tolist())
        for channel, d, keep in streams
        if keep[j]
    ]
    messages = reader.iter_messages(log_time_order=False)
    got = [(m.channel_id, m.log_time, m.data) for _, _, m in messages]
    assert got == expected
    assert summary.statistics is not None
    assert summary.statistics.message_count == len(expected)
    assert len(summary.chunk_indexes) == summary.statistics.chunk_count > 1


def test_bad_blocks_are_refused_naming_the_field() -> None:
    ok = np.zeros((3, 4), np.uint8)
    keep = np.ones(3, bool)
    with pytest.raises(ValueError, match=r"Stream\.channel"):
        Stream(0, ok, keep)
    with pytest.raises(ValueError, match=r"Stream\.data"):
        Stream(1, ok.astype(np.int64), keep)
    with pytest.raises(ValueError, match=r"Stream\.keep"):
        Stream(1, ok, keep.astype(np.int8))  # an integer mask would pick bytes by index
    with pytest.raises(ValueError, match=r"Stream\.keep"):
        Stream(1, ok, keep[:2])
    w = BulkWriter(io.BytesIO(), chunk_size=100)
    with pytest.raises(ValueError, match="times_ns"):
        w.add_block(np.array([0.0, 1.0, 2.0]), [Stream(1, ok, keep)])
    with pytest.raises(ValueError, match="times_ns"):
        w.add_block(np.array([-1, 0, 1]), [Stream(1, ok, keep)])
    with pytest.raises(ValueError, match="channel 1 has 3 steps, the block 2"):
        w.add_block(np.array([0, 1]), [Stream(1, ok, keep)])
