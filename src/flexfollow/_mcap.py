"""An MCAP writer for many fixed-size messages at once (:func:`flexfollow.logs.write_mcap`).

The ``mcap`` package's :class:`mcap.writer.Writer` handles one message per call
in Python (about 20 µs each: a 10-minute pair's 30 000 messages took 0.2 s,
more than anything else its log costs). :class:`BulkWriter` writes the same
file from arrays: every message record of a block is built by numpy (a
structured array of every stream's record side by side per time step, the
records not kept masked out), the chunks are cut where that writer cuts them
(once a record takes the chunk past ``chunk_size`` bytes), and each chunk's
message indexes, the statistics and the summary come out as it writes them.
The file is byte for byte the one
``Writer(stream, chunk_size=…, compression=CompressionType.ZSTD)`` writes for
the same calls (tested); the records other than messages and message indexes
(a handful per file) are that package's own record classes.

The MCAP format: https://mcap.dev/spec (records: opcode u8, length u64, fields
little-endian; a chunk holds schema, channel and message records, zstd-compressed;
after each chunk one message index per channel, (log time, offset in the
chunk) per message; a summary section repeats schemas and channels, then
statistics, chunk, attachment and metadata indexes and the summary offsets).
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Mapping, Sequence
from typing import IO

import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

MAGIC = b"\x89MCAP0\r\n"

_MESSAGE_FIELDS = 22
"""Bytes of a message record's fields before its data: channel u16, sequence
u32, log time u64, publish time u64."""

_RECORD_HEAD = 9
"""Bytes of every record's opcode (u8) and length (u64)."""

_ROWS_BYTES = 8 * 1024 * 1024
"""Bytes of message rows :meth:`BulkWriter.add_block` builds at a time (its memory)."""


def _bytes(record: object) -> bytes:
    """One record (of :mod:`mcap.records`) as its bytes."""
    rb = RecordBuilder()
    record.write(rb)  # type: ignore[attr-defined]
    data: bytes = rb.end()  # type: ignore[no-untyped-call]
    return data


def _record_dtype(size: int) -> np.dtype:
    """A whole message record with ``size`` bytes of data, packed."""
    return np.dtype(
        {
            "names": ["op", "length", "channel", "sequence", "log", "publish", "data"],
            "formats": ["u1", "<u8", "<u2", "<u4", "<u8", "<u8", f"V{size}" if size else "V0"],
            "offsets": [0, 1, 9, 11, 15, 23, 31],
            "itemsize": _RECORD_HEAD + _MESSAGE_FIELDS + size,
        }
    )


class Stream:
    """One channel's messages of a block: ``data`` (N, size) uint8, one fixed-size
    payload per time step, ``keep`` (N,) which of them to write."""

    __slots__ = ("channel", "data", "keep", "size")

    def __init__(self, channel: int, data: np.ndarray, keep: np.ndarray) -> None:
        if isinstance(channel, bool) or not isinstance(channel, int) or not 1 <= channel < 2**16:
            raise ValueError(f"Stream.channel must be a channel id in 1-65535, got {channel!r}")
        if not isinstance(data, np.ndarray) or data.dtype != np.uint8 or data.ndim != 2:
            raise ValueError(
                f"Stream.data must be a (N, size) uint8 array, got {getattr(data, 'dtype', data)!r}"
                f" of shape {getattr(data, 'shape', None)}"
            )
        if (
            not isinstance(keep, np.ndarray)
            or keep.dtype != np.bool_
            or keep.shape != data.shape[:1]
        ):
            raise ValueError(
                f"Stream.keep must be a ({data.shape[0]},) bool array like data's rows, got "
                f"{getattr(keep, 'dtype', keep)!r} of shape {getattr(keep, 'shape', None)}"
            )
        self.channel = channel
        self.data = data
        self.keep = keep
        self.size = int(data.shape[1])


class BulkWriter:
    """Write an MCAP file (module docstring): :meth:`start`, schemas, metadata and
    channels, blocks of messages (:meth:`add_block`), :meth:`finish`."""

    def __init__(self, stream: IO[bytes], *, chunk_size: int) -> None:
        self._out = stream
        self._chunk_size = chunk_size
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._metadata_count = 0
        self._message_count = 0
        self._start_time = 0
        self._end_time = 0
        self._counts: dict[int, int] = {}  # per channel, in order of its first message
        self._chunk_count = 0
        self._reset_chunk()

    # -- the chunk in progress ------------------------------------------------
    def _reset_chunk(self) -> None:
        self._parts: list[bytes] = []
        self._size = 0  # bytes in the chunk so far
        self._index_parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._n_messages = 0

    def _add_record(self, record: bytes) -> None:
        """A schema or channel record into the chunk (then cut it if it is full)."""
        self._parts.append(record)
        self._size += len(record)
        if self._size > self._chunk_size:
            self._finish_chunk()

    def _finish_chunk(self) -> None:
        if self._n_messages == 0:  # as the reference writer: no chunk without messages
            return
        self._chunk_count += 1
        data = b"".join(self._parts)
        channels, times, offsets = (np.concatenate(p) for p in zip(*self._index_parts, strict=True))
        compressed = zstandard.compress(data)
        chunk = Chunk(
            compression="zstd",
            data=compressed,
            message_start_time=int(times.min()),
            message_end_time=max(0, int(times.max())),
            uncompressed_crc=zlib.crc32(data),
            uncompressed_size=len(data),
        )
        start = self._out.tell()
        chunk_record = _bytes(chunk)
        self._out.write(chunk_record)
        index_start = start + len(chunk_record)
        # one message index per channel, in the order of its first message in the chunk
        firsts = np.unique(channels, return_index=True)
        order = np.argsort(firsts[1], kind="stable")
        index_offsets: dict[int, int] = {}
        pieces: list[bytes] = []
        written = 0
        for c in firsts[0][order].tolist():
            mine = channels == c
            pairs = np.empty((int(mine.sum()), 2), dtype="<u8")
            pairs[:, 0] = times[mine]
            pairs[:, 1] = offsets[mine]
            body = pairs.tobytes()
            head = struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 2 + 4 + len(body), c, len(body))
            index_offsets[c] = index_start + written
            pieces.append(head)
            pieces.append(body)
            written += len(head) + len(body)
        self._out.write(b"".join(pieces))
        self._chunk_indexes.append(
            ChunkIndex(
                message_start_time=chunk.message_start_time,
                message_end_time=chunk.message_end_time,
                chunk_start_offset=start,
                chunk_length=len(chunk_record),
                message_index_offsets=index_offsets,
                message_index_length=written,
                compression="zstd",
                compressed_size=len(compressed),
                uncompressed_size=len(data),
            )
        )
        self._reset_chunk()

    # -- the file ---------------------------------------------------------------
    def start(self, *, profile: str, library: str) -> None:
        self._out.write(MAGIC)
        self._out.write(_bytes(Header(profile, library)))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = Schema(id=len(self._schemas) + 1, data=data, encoding=encoding, name=name)
        self._schemas.append(schema)
        self._add_record(_bytes(schema))
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int) -> int:
        channel = Channel(
            id=len(self._channels) + 1,
            topic=topic,
            message_encoding=message_encoding,
            schema_id=schema_id,
            metadata={},
        )
        self._channels.append(channel)
        self._add_record(_bytes(channel))
        return channel.id

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """A metadata record, outside the chunks (where the reference writer puts it)."""
        offset = self._out.tell()
        record = _bytes(Metadata(name=name, metadata=dict(data)))
        self._out.write(record)
        self._metadata_count += 1
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=len(record), name=name))

    def add_block(self, times_ns: np.ndarray, streams: Sequence[Stream]) -> None:
        """The messages of ``len(times_ns)`` time steps, each step's streams in the
        order given (step j: every stream with ``keep[j]``, then step j + 1). Log
        and publish time are the step's ``times_ns``; the sequence number is 0."""
        times_ns = np.asarray(times_ns)
        if times_ns.ndim != 1 or times_ns.dtype.kind not in "iu":
            raise ValueError(
                f"add_block: times_ns must be a 1-D integer array [ns], got {times_ns.dtype} "
                f"of shape {times_ns.shape}"
            )
        n = int(times_ns.shape[0])
        if n and (int(times_ns.min()) < 0 or int(times_ns.max()) >= 2**64):
            raise ValueError("add_block: times_ns must lie in [0, 2**64) ns")
        for s in streams:
            if s.keep.shape[0] != n:
                raise ValueError(
                    f"add_block: channel {s.channel} has {s.keep.shape[0]} steps, the block {n}"
                )
        if n == 0 or not streams:
            return
        keep = np.stack([s.keep for s in streams], axis=1)  # (n, S)
        sizes = np.array([_RECORD_HEAD + _MESSAGE_FIELDS + s.size for s in streams])
        # every record in the order written: its channel, time and size
        rows, cols = np.nonzero(keep)
        if rows.size == 0:
            return
        rec_channel = np.array([s.channel for s in streams], dtype=np.int64)[cols]
        rec_time = np.asarray(times_ns, dtype=np.int64)[rows]
        rec_size = sizes[cols]
        data = self._block_bytes(times_ns, streams, keep)
        ends = np.cumsum(rec_size)
        starts = ends - rec_size
        # cut chunks where the reference writer does: after the record that takes
        # the chunk beyond chunk_size bytes
        first, byte0 = 0, 0
        total = rows.size
        while first < total:
            over = np.searchsorted(
                ends[first:], self._chunk_size - self._size + byte0, side="right"
            )
            last = min(total, first + int(over) + 1)  # records first … last − 1
            byte1 = int(ends[last - 1])
            self._parts.append(data[byte0:byte1])
            offsets = self._size + (starts[first:last] - byte0)
            self._index_parts.append((rec_channel[first:last], rec_time[first:last], offsets))
            self._n_messages += last - first
            self._size += byte1 - byte0
            self._count_messages(rec_channel[first:last], rec_time[first:last])
            if self._size > self._chunk_size:
                self._finish_chunk()
            first, byte0 = last, byte1

    def _count_messages(self, channels: np.ndarray, times: np.ndarray) -> None:
        if self._message_count == 0:
            self._start_time = int(times[0])
        self._start_time = min(self._start_time, int(times.min()))
        self._end_time = max(self._end_time, int(times.max()))
        self._message_count += int(channels.size)
        firsts = np.unique(channels, return_index=True, return_counts=True)
        for j in np.argsort(firsts[1], kind="stable").tolist():
            c = int(firsts[0][j])
            self._counts[c] = self._counts.get(c, 0) + int(firsts[2][j])

    @staticmethod
    def _block_bytes(times_ns: np.ndarray, streams: Sequence[Stream], keep: np.ndarray) -> bytes:
        """The message records of a block, in order (step by step, each step's
        streams in order): every stream's record of every step side by side in
        one structured row per step, then the bytes of the records kept picked
        out row by row (a boolean mask; rows a few MiB at a time)."""
        formats = [_record_dtype(s.size) for s in streams]
        sizes = [f.itemsize for f in formats]
        offsets = np.cumsum([0, *sizes]).tolist()
        row = np.dtype(
            {
                "names": [f"r{i}" for i in range(len(streams))],
                "formats": formats,
                "offsets": offsets[:-1],
                "itemsize": offsets[-1],
            }
        )
        # which stream each byte of a row belongs to
        owner = np.repeat(np.arange(len(streams)), sizes)
        times = np.asarray(times_ns, dtype="<u8")
        n = keep.shape[0]
        per = max(1, _ROWS_BYTES // max(1, row.itemsize))
        out: list[bytes] = []
        for a in range(0, n, per):
            b = min(n, a + per)
            rec = np.zeros(b - a, dtype=row)
            for i, s in enumerate(streams):
                r = rec[f"r{i}"]
                r["op"] = Opcode.MESSAGE
                r["length"] = _MESSAGE_FIELDS + s.size
                r["channel"] = s.channel
                r["log"] = times[a:b]
                r["publish"] = times[a:b]
                if s.size:
                    r["data"] = np.ascontiguousarray(s.data[a:b]).view(f"V{s.size}").ravel()
            raw = rec.view(np.uint8).reshape(b - a, row.itemsize)
            out.append(raw[keep[a:b][:, owner]].tobytes())
        return b"".join(out)

    def finish(self) -> None:
        """The last chunk, the data end, the summary section and the footer."""
        self._finish_chunk()
        self._out.write(_bytes(DataEnd(0)))
        summary_start = self._out.tell()
        sb = RecordBuilder()
        offsets: list[SummaryOffset] = []

        def group(opcode: Opcode, records: Sequence[object]) -> None:
            at = sb.count
            for r in records:
                r.write(sb)  # type: ignore[attr-defined]
            offsets.append(SummaryOffset(opcode, summary_start + at, sb.count - at))

        group(Opcode.SCHEMA, self._schemas)
        group(Opcode.CHANNEL, self._channels)
        stats = Statistics(
            attachment_count=0,
            channel_count=len(self._channels),
            channel_message_counts=dict(self._counts),
            chunk_count=self._chunk_count,
            message_count=self._message_count,
            metadata_count=self._metadata_count,
            message_start_time=self._start_time,
            message_end_time=self._end_time,
            schema_count=len(self._schemas),
        )
        group(Opcode.STATISTICS, [stats])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, [])
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        summary_offset_start = summary_start + sb.count
        for o in offsets:
            o.write(sb)
        summary: bytes = sb.end()  # type: ignore[no-untyped-call]
        crc = zlib.crc32(summary)
        crc = zlib.crc32(
            struct.pack(
                "<BQQQ",
                Opcode.FOOTER,
                8 + 8 + 4,
                0 if not summary else summary_start,
                summary_offset_start,
            ),
            crc,
        )
        self._out.write(summary)
        footer = Footer(
            summary_start=0 if not summary else summary_start,
            summary_offset_start=summary_offset_start,
            summary_crc=crc,
        )
        self._out.write(_bytes(footer))
        self._out.write(MAGIC)
