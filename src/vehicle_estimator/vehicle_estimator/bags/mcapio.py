"""MCAP files: a linear reader that survives truncation and a chunked writer for row batches.

Reader: walks the records of the data section in file order (chunks decompressed one at a
time, zstd or lz4), keeping only the channels asked for. It needs neither the summary nor the
footer, so a recording that was cut off is read up to its last complete record and the error
says where that was. When the summary is there it is used up front (topics, counts) and to skip
chunks that hold none of the wanted channels.

Writer: the same file structure as rosbags' MCAP storage (ros2 profile; chunks with message
indexes; schemas, channels, chunk indexes, statistics, a ``rosbag2`` metadata record and summary
offsets in the summary), so rosbags, the mcap library and Foxglove read its files. Messages of
several channels that share a time stamp are written as one numpy block per chunk (the replay
writes four estimator topics per filter step), which is what makes writing cheap.
"""
from __future__ import annotations

import functools
import io
import os
import struct
import zlib
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import numpy as np

from .errors import BagCorruptError, BagFormatError, BagTruncatedError

MAGIC = b'\x89MCAP0\r\n'
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_ATTACHMENT, OP_ATTACHMENT_INDEX = 0x07, 0x08, 0x09, 0x0A
OP_STATISTICS, OP_METADATA, OP_METADATA_INDEX, OP_SUMMARY_OFFSET, OP_DATA_END = 0x0B, 0x0C, 0x0D, 0x0E, 0x0F
LIBRARY = 'vehicle-estimator bags'

_REC = struct.Struct('<BQ')
_MSG = struct.Struct('<HIQ')
_U16 = struct.Struct('<H')
_U32 = struct.Struct('<I')
_U64 = struct.Struct('<Q')


@functools.lru_cache(maxsize=1)
def _zstd():
    """The zstd module (looked up once: a failed import searches sys.path every time)."""
    try:
        from compression import zstd          # Python >= 3.14
    except ImportError:
        from backports import zstd            # installed with rosbags
    return zstd


def decompress(data: bytes, compression: str, size: int) -> bytes:
    if compression == '':
        return data
    if compression == 'zstd':
        return _zstd().decompress(data)
    if compression == 'lz4':
        import lz4.frame
        return lz4.frame.decompress(data)
    raise BagFormatError(f'unsupported MCAP chunk compression {compression!r} (zstd, lz4 or none)')


def _string(buf: bytes | memoryview, pos: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, pos)
    end = pos + 4 + n
    if end > len(buf):
        raise ValueError('string runs past its record')
    return bytes(buf[pos + 4:end]).decode('utf-8'), end


def _str_map(buf: bytes | memoryview, pos: int) -> tuple[dict[str, str], int]:
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    end = pos + n
    out = {}
    while pos < end:
        k, pos = _string(buf, pos)
        v, pos = _string(buf, pos)
        out[k] = v
    return out, end


def _bytes_field(buf: bytes | memoryview, pos: int) -> tuple[bytes, int]:
    (n,) = _U32.unpack_from(buf, pos)
    return bytes(buf[pos + 4:pos + 4 + n]), pos + 4 + n


class _ConsumerError(Exception):
    """Carries an exception raised by a batch consumer past the reader's own error handling."""

    def __init__(self, error: Exception) -> None:
        super().__init__(str(error))
        self.error = error


@dataclass
class Schema:
    id: int
    name: str
    encoding: str
    data: str


@dataclass
class Channel:
    id: int
    topic: str
    schema_id: int
    message_encoding: str
    metadata: dict[str, str] = field(default_factory=dict)


@dataclass
class ScanResult:
    """Messages of the wanted channels in file order: per channel, log times and raw data."""

    times: dict[int, list[int]]
    datas: dict[int, list[bytes]]
    order: dict[int, list[int]]        # global message number (file order) of each message
    messages: int = 0                  # messages of any channel read
    error: Exception | None = None     # BagReadError when the file ended early or is damaged
    offset: int = 0                    # bytes read (the start of the record that failed)


class McapReader:
    """Records of one MCAP file. ``schemas``/``channels`` come from the summary when the file
    has one and grow during :meth:`scan` otherwise (a truncated file has no summary)."""

    def __init__(self, path: str | os.PathLike, data: bytes | None = None) -> None:
        self.path = str(path)
        self._data = data
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.counts: dict[int, int] | None = None
        self.chunk_channels: dict[int, set[int]] = {}     # chunk offset -> channel ids (from the summary)
        self.has_summary = False
        self.profile = ''
        with self._open() as fh:
            self.size = fh.seek(0, io.SEEK_END)
            fh.seek(0)
            head = fh.read(8)
            if head != MAGIC:
                what = 'empty' if not head else f'starts with {head[:8]!r}'
                raise BagFormatError(f'{self.path}: not an MCAP file ({what}; an MCAP file starts with {MAGIC!r})')
            self._read_header(fh)
            self.data_start = fh.tell()
            try:
                self._read_summary(fh)
            except (struct.error, ValueError, UnicodeDecodeError):
                self.has_summary = False          # a damaged summary: the linear scan still works
                self.schemas.clear()
                self.channels.clear()
                self.counts = None
                self.chunk_channels.clear()

    def _open(self) -> BinaryIO:
        if self._data is not None:
            return io.BytesIO(self._data)
        return open(self.path, 'rb')   # noqa: SIM115 - closed by the with blocks

    def _read_header(self, fh: BinaryIO) -> None:
        head = fh.read(9)
        if len(head) < 9:
            raise BagTruncatedError(f'{self.path}: file ends inside the MCAP header (size {self.size} bytes)',
                                    path=self.path, offset=8, size=self.size)
        op, ln = _REC.unpack(head)
        if op != OP_HEADER:
            raise BagFormatError(f'{self.path}: MCAP header record missing (opcode {op:#x})')
        if 17 + ln > self.size:
            raise BagTruncatedError(f'{self.path}: file ends inside the MCAP header', path=self.path, offset=8,
                                    size=self.size)
        body = fh.read(ln)
        try:
            self.profile, _ = _string(body, 0)
        except (struct.error, ValueError, UnicodeDecodeError) as exc:
            raise BagFormatError(f'{self.path}: malformed MCAP header record ({exc})') from None

    def _read_summary(self, fh: BinaryIO) -> None:
        if self.size < self.data_start + 37:
            return
        fh.seek(self.size - 37)
        tail = fh.read(37)
        if tail[-8:] != MAGIC or tail[0] != OP_FOOTER:
            return
        summary_start = _U64.unpack_from(tail, 9)[0]
        if not summary_start or not self.data_start <= summary_start <= self.size - 37:
            return
        fh.seek(summary_start)
        buf = fh.read(self.size - 37 - summary_start)
        pos = 0
        meta_offsets = []
        while pos + 9 <= len(buf):
            op, ln = _REC.unpack_from(buf, pos)
            body = memoryview(buf)[pos + 9:pos + 9 + ln]
            if len(body) < ln:
                raise ValueError('summary record runs past the footer')
            if op == OP_SCHEMA:
                self._schema(body)
            elif op == OP_CHANNEL:
                self._channel(body)
            elif op == OP_STATISTICS:
                counts, _ = _u16_u64_map(body, 42)
                self.counts = counts
            elif op == OP_CHUNK_INDEX:
                start = _U64.unpack_from(body, 16)[0]
                offsets, _ = _u16_u64_map(body, 32)
                self.chunk_channels[start] = set(offsets)
            elif op == OP_METADATA_INDEX:
                meta_offsets.append(_U64.unpack_from(body, 0)[0])
            pos += 9 + ln
        for off in meta_offsets:
            if not self.data_start <= off < self.size - 9:
                raise ValueError('metadata index points outside the file')
            fh.seek(off)
            op, ln = _REC.unpack(fh.read(9))
            if op == OP_METADATA and off + 9 + ln <= self.size:
                self._metadata(fh.read(ln))
        self.has_summary = True

    def _schema(self, body: bytes | memoryview) -> None:
        (sid,) = _U16.unpack_from(body, 0)
        name, p = _string(body, 2)
        enc, p = _string(body, p)
        data, _ = _bytes_field(body, p)
        self.schemas[sid] = Schema(sid, name, enc, data.decode('utf-8', 'replace'))

    def _channel(self, body: bytes | memoryview) -> None:
        cid, sid = struct.unpack_from('<HH', body, 0)
        topic, p = _string(body, 4)
        enc, p = _string(body, p)
        meta, _ = _str_map(body, p)
        self.channels[cid] = Channel(cid, topic, sid, enc, meta)

    def _metadata(self, body: bytes | memoryview) -> None:
        name, p = _string(body, 0)
        meta, _ = _str_map(body, p)
        self.metadata[name] = meta

    def scan(self, wanted: Iterable[int] | None = None, wanted_topics: Iterable[str] | None = None,
             first_number: int = 0, on_batch: Callable[[ScanResult], None] | None = None,
             batch_messages: int = 20000) -> ScanResult:
        """Read the data section; keep messages of channel ids ``wanted`` or topics
        ``wanted_topics`` (None for both: every channel). Never raises on damage: the error is
        returned in the result together with everything read before it.

        With ``on_batch`` the kept messages are handed over in batches of about
        ``batch_messages`` (at chunk boundaries) instead of being collected, so memory stays
        bounded; the returned result then holds no messages, only the counts and the error."""
        state = _Scan(self, wanted, wanted_topics, first_number, on_batch)
        self._scan_file(state, batch_messages)
        res = state.res
        res.offset = state.pos
        try:
            state.flush()
        except _ConsumerError as exc:
            raise exc.error from None
        return res

    def _scan_file(self, state: _Scan, batch_messages: int) -> None:
        """The records of the data section into ``state``; damage ends the read with the error in
        ``state.res.error`` (a consumer's error is raised as it is)."""
        res = state.res
        with self._open() as fh:
            fh.seek(self.data_start)
            state.pos = self.data_start
            try:
                self._scan_records(fh, state, batch_messages)
            except (BagTruncatedError, BagCorruptError) as exc:
                pos, last_time = state.pos, state.last_time
                res.error = type(exc)(f'{self.path}: {exc}; read up to byte {pos} of {self.size}: {res.messages} '
                                      f'messages, the last at log time {_fmt_ns(last_time)}', path=self.path,
                                      offset=pos, size=self.size, messages=res.messages, last_time_ns=last_time)
            except (struct.error, ValueError, UnicodeDecodeError) as exc:
                pos, last_time = state.pos, state.last_time
                res.error = BagCorruptError(f'{self.path}: malformed record at byte {pos} ({exc}); read up to byte '
                                            f'{pos} of {self.size}: {res.messages} messages, the last at log time '
                                            f'{_fmt_ns(last_time)}', path=self.path, offset=pos, size=self.size,
                                            messages=res.messages, last_time_ns=last_time)
            except _ConsumerError as exc:
                raise exc.error from None

    def _scan_records(self, fh: BinaryIO, state: _Scan, batch_messages: int) -> None:
        """The top-level records from ``state.pos`` to the end of the data section: chunks (skipped
        where the summary says they hold no wanted channel), messages, schemas, channels,
        metadata. Raises at damage, with ``state.pos`` at the start of the damaged record."""
        while True:
            head = fh.read(9)
            if not head:
                break          # no DataEnd/footer: an unfinished file, all records complete
            if len(head) < 9:
                start, state.pos = state.pos, self.size
                raise BagTruncatedError(f'cut off: the file ends inside the header of a record that starts '
                                        f'at byte {start}')
            op, ln = _REC.unpack(head)
            if op in (OP_DATA_END, OP_FOOTER):
                break
            pos = state.pos
            if pos + 9 + ln > self.size:
                what = 'chunk' if op == OP_CHUNK else f'record (opcode {op:#x})'
                if op == OP_CHUNK:
                    # a chunk cut off by the end of the file: keep its complete records
                    state.chunk_records(self._partial_chunk(fh.read()), pos, partial=True)
                state.pos = self.size
                raise BagTruncatedError(f'cut off: the file ends inside a {what} of {9 + ln} bytes that '
                                        f'starts at byte {pos}')
            if op == OP_CHUNK and not state.everything and pos in self.chunk_channels:
                if not any(state.accept(c) for c in self.chunk_channels[pos]):
                    fh.seek(ln, io.SEEK_CUR)
                    state.pos = pos + 9 + ln
                    continue
            body = fh.read(ln)
            if op == OP_CHUNK:
                state.chunk_records(self._chunk_records(body, pos), pos)
            elif op in (OP_MESSAGE, OP_SCHEMA, OP_CHANNEL, OP_METADATA):
                state.records(head + body, pos, False)
            state.pos = pos + 9 + ln
            if state.kept >= batch_messages:
                state.flush()

    def _partial_chunk(self, body: bytes) -> bytes:
        """As much of a cut-off chunk's records as its compressed prefix decompresses to."""
        try:
            comp, p = _string(body, 28)
            data = body[p + 8:]
            if comp == '':
                return data
            if comp == 'zstd':
                return _zstd().ZstdDecompressor().decompress(data)
            if comp == 'lz4':
                import lz4.frame
                return lz4.frame.LZ4FrameDecompressor().decompress(data)
        except Exception:   # noqa: BLE001 - nothing recoverable
            return b''
        return b''

    def _chunk_records(self, body: bytes, pos: int) -> bytes:
        if len(body) < 40:
            raise BagCorruptError(f'chunk record of {len(body)} bytes at byte {pos} is too short')
        usize = _U64.unpack_from(body, 16)[0]
        (crc,) = _U32.unpack_from(body, 24)
        comp, p = _string(body, 28)
        (csize,) = _U64.unpack_from(body, p)
        data = body[p + 8:p + 8 + csize]
        if len(data) < csize:
            raise BagCorruptError(f'chunk at byte {pos}: {csize} compressed bytes announced, {len(data)} present')
        try:
            raw = decompress(data, comp, usize)
        except BagFormatError:
            raise
        except Exception as exc:   # noqa: BLE001 - zstd/lz4 raise their own errors
            raise BagCorruptError(f'chunk at byte {pos}: {comp} decompression failed ({exc})') from None
        if len(raw) != usize:
            raise BagCorruptError(f'chunk at byte {pos}: {len(raw)} bytes after decompression, {usize} announced')
        if crc and zlib.crc32(raw) != crc:
            raise BagCorruptError(f'chunk at byte {pos}: CRC mismatch')
        return raw


class _Scan:
    """The state of one :meth:`McapReader.scan`: which channels are kept, the messages kept so
    far (per channel, in ``res``), the global message number, the position in the file and the
    last log time read (for the error message)."""

    def __init__(self, reader: McapReader, wanted: Iterable[int] | None, wanted_topics: Iterable[str] | None,
                 first_number: int, on_batch: Callable[[ScanResult], None] | None) -> None:
        self.reader = reader
        self.want_ids = None if wanted is None else set(wanted)
        self.want_topics = None if wanted_topics is None else set(wanted_topics)
        self.everything = self.want_ids is None and self.want_topics is None
        self.on_batch = on_batch
        self.res = ScanResult({}, {}, {})
        self.times, self.datas, self.order = self.res.times, self.res.datas, self.res.order
        self.number = first_number
        self.last_time: int | None = None
        self.kept = 0                      # messages kept since the last batch
        self.pos = reader.data_start
        self.wanted_cache: dict[int, bool] = {}
        self.walk = _walker()

    def accept(self, cid: int) -> bool:
        """Whether channel ``cid`` is wanted (as far as the channels known now tell)."""
        if self.everything:
            return cid in self.reader.channels
        if self.want_ids is not None and cid in self.want_ids:
            return True
        ch = self.reader.channels.get(cid)
        return self.want_topics is not None and ch is not None and ch.topic in self.want_topics

    def first_sight(self, cid: int) -> bool:
        """``accept`` for a channel not in the cache: remembered, with empty lists if kept."""
        keep = self.wanted_cache[cid] = self.accept(cid)
        if keep:
            self.times[cid], self.datas[cid], self.order[cid] = [], [], []
        return keep

    def flush(self) -> None:
        """Hand the kept messages to ``on_batch`` (if any) and start a new batch."""
        if self.on_batch is None or not self.kept:
            return
        times, datas, order = self.times, self.datas, self.order
        try:
            self.on_batch(ScanResult(dict(times), dict(datas), dict(order), self.kept))
        except Exception as exc:     # the consumer's error, not the file's: passed on unchanged
            raise _ConsumerError(exc) from exc
        for cid in list(times):
            times[cid], datas[cid], order[cid] = [], [], []
        self.kept = 0

    def chunk_records(self, buf: bytes, base: int, partial: bool = False) -> None:
        """The records of a decompressed chunk: message records at once (compiled walk,
        columns per channel); a chunk with other records (schemas, channels) record by
        record, in order."""
        if self.walk is None:
            self.records(buf, base, True, partial)
            return
        ops, starts, ends, chans, lts, status, where, length = self.walk(np.frombuffer(buf, np.uint8), partial)
        if len(ops) and bool((ops != OP_MESSAGE).any()):
            self.records(buf, base, True, partial)
            return
        m = len(ops)
        if m:
            times, datas, order, number = self.times, self.datas, self.order, self.number
            ids, first = np.unique(chans, return_index=True)
            for cid in ids[np.argsort(first)].tolist():
                keep = self.wanted_cache.get(cid)
                if keep is None:
                    keep = self.first_sight(cid)
                if not keep:
                    continue
                sel = np.flatnonzero(chans == cid)
                times[cid] += lts[sel].tolist()
                datas[cid] += [buf[a:b] for a, b in zip((starts[sel] + 22).tolist(), ends[sel].tolist())]
                order[cid] += (number + sel).tolist()
                self.kept += len(sel)
            self.number += m
            self.res.messages += m
            self.last_time = int(lts[m - 1])
        if status == 1:
            raise BagCorruptError(f'record header cut at byte {where} of a chunk', offset=base)
        if status == 2:
            raise BagCorruptError(f'record of {length} bytes runs past its chunk', offset=base)
        if status == 3:
            raise struct.error('unpack_from requires a buffer of at least 22 bytes')

    def records(self, buf: bytes | memoryview, base: int, in_chunk: bool, partial: bool = False) -> None:
        """Records one by one: messages kept or counted, schemas and channels (and, outside
        chunks, metadata) added to the reader. ``partial``: a cut-off last record ends the
        buffer instead of being an error."""
        reader, cache = self.reader, self.wanted_cache
        times, datas, order = self.times, self.datas, self.order
        number, kept, messages, last_time = self.number, self.kept, 0, self.last_time
        n = len(buf)
        p = 0
        unpack_rec, unpack_msg = _REC.unpack_from, _MSG.unpack_from
        try:
            while p < n:
                if p + 9 > n:
                    if partial:
                        return
                    raise BagCorruptError(f'record header cut at byte {p} of a chunk', offset=base)
                op, ln = unpack_rec(buf, p)
                b = p + 9
                e = b + ln
                if e > n:
                    if partial:
                        return
                    raise BagCorruptError(f'record of {ln} bytes runs past its chunk', offset=base)
                if op == OP_MESSAGE:
                    cid, _seq, lt = unpack_msg(buf, b)
                    keep = cache.get(cid)
                    if keep is None:
                        keep = self.first_sight(cid)
                    if keep:
                        times[cid].append(lt)
                        datas[cid].append(bytes(buf[b + 22:e]))
                        order[cid].append(number)
                        kept += 1
                    number += 1
                    messages += 1
                    last_time = lt
                elif op == OP_SCHEMA:
                    reader._schema(buf[b:e])
                elif op == OP_CHANNEL:
                    reader._channel(buf[b:e])
                    cache.pop(_U16.unpack_from(buf, b)[0], None)
                elif op == OP_METADATA and not in_chunk:
                    reader._metadata(buf[b:e])
                p = e
        finally:
            self.number, self.kept, self.last_time = number, kept, last_time
            self.res.messages += messages


_WALK = None


def _walker():
    """The compiled record walker (:mod:`._walk`, numba, cached on disk), or None without numba."""
    global _WALK
    if _WALK is None:
        try:
            from ._walk import walk_records
            _WALK = walk_records
        except ImportError:          # pragma: no cover - numba is a dependency of the filters
            _WALK = False
    return _WALK or None


def _u16_u64_map(body: bytes | memoryview, pos: int) -> tuple[dict[int, int], int]:
    (n,) = _U32.unpack_from(body, pos)
    pos += 4
    out = {}
    for i in range(n // 10):
        k, v = struct.unpack_from('<HQ', body, pos + 10 * i)
        out[k] = v
    return out, pos + n


def _fmt_ns(t: int | None) -> str:
    return 'none' if t is None else f'{t / 1e9:.3f} s'


# -- writer -------------------------------------------------------------------------------------
def _s(text: str) -> bytes:
    b = text.encode('utf-8')
    return _U32.pack(len(b)) + b


def _smap(items: Mapping[str, str]) -> bytes:
    body = b''.join(_s(k) + _s(v) for k, v in items.items())
    return _U32.pack(len(body)) + body


def _record(op: int, body: bytes) -> bytes:
    return _REC.pack(op, len(body)) + body


class McapWriter:
    """Chunked, indexed MCAP (ros2 profile). Deterministic: the same calls give the same bytes."""

    def __init__(self, path: str | os.PathLike, compression: str = 'zstd', chunk_size: int = 1 << 20,
                 zstd_level: int = 1) -> None:
        if compression not in ('zstd', 'lz4', ''):
            raise ValueError(f"compression must be 'zstd', 'lz4' or '', got {compression!r}")
        self.path = Path(path)
        self.fh = open(self.path, 'xb')   # noqa: SIM115 - closed in close()/abort()
        self.compression = compression
        self.chunk_size = chunk_size
        self.zstd_level = zstd_level
        self.schemas: list[bytes] = []
        self.channel_records: list[bytes] = []
        self.chunk_indexes: list[bytes] = []
        self.metadata: list[tuple[str, dict[str, str]]] = []
        self.counts: dict[int, int] = {}
        self.start = 2 ** 64 - 1
        self.end = 0
        self.fh.write(MAGIC)
        self.fh.write(_record(OP_HEADER, _s('ros2') + _s(LIBRARY)))
        self._reset_chunk()

    def _reset_chunk(self) -> None:
        self.parts: list[bytes] = []
        self.chunk_len = 0
        self.chunk_start = 2 ** 64 - 1
        self.chunk_end = 0
        self.index: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}

    def add_schema(self, name: str, encoding: str, data: str) -> int:
        sid = len(self.schemas) + 1
        b = data.encode('utf-8')
        rec = _record(OP_SCHEMA, _U16.pack(sid) + _s(name) + _s(encoding) + _U32.pack(len(b)) + b)
        self.schemas.append(rec)
        self._flush_chunk()
        self.fh.write(rec)
        return sid

    def add_channel(self, topic: str, schema_id: int, encoding: str = 'cdr',
                    metadata: Mapping[str, str] | None = None) -> int:
        cid = len(self.channel_records) + 1
        rec = _record(OP_CHANNEL, struct.pack('<HH', cid, schema_id) + _s(topic) + _s(encoding)
                      + _smap(metadata or {}))
        self.channel_records.append(rec)
        self.counts[cid] = 0
        self._flush_chunk()
        self.fh.write(rec)
        return cid

    def add_metadata(self, name: str, items: Mapping[str, str]) -> None:
        self.metadata.append((name, dict(items)))

    def write(self, channel: int, log_time: int, data: bytes) -> None:
        """One message."""
        rec = _REC.pack(OP_MESSAGE, 22 + len(data)) + _MSG.pack(channel, 0, log_time) + _U64.pack(log_time) + data
        self._index(channel, np.array([log_time], np.uint64), np.array([self.chunk_len], np.uint64))
        self._append(rec, log_time, log_time)
        self.counts[channel] += 1

    def write_rows(self, channels: Sequence[int], log_times: np.ndarray, blocks: Sequence[np.ndarray]) -> None:
        """Messages of several channels per time stamp: ``blocks[j]`` (n, L_j) uint8 holds the
        serialised message of ``channels[j]`` at ``log_times[k]`` in row k; written in the order
        k, then j."""
        lt = np.asarray(log_times, dtype=np.uint64)
        n = len(lt)
        if n == 0:
            return
        fields = []
        for j, (cid, blk) in enumerate(zip(channels, blocks)):
            L = blk.shape[1]
            fields.append((f'm{j}', np.dtype([('op', 'u1'), ('len', '<u8'), ('ch', '<u2'), ('seq', '<u4'),
                                               ('lt', '<u8'), ('pt', '<u8'), ('data', 'u1', (L,))])))
        dt = np.dtype(fields)
        arr = np.empty(n, dtype=dt)
        prefix = []
        acc = 0
        for j, (cid, blk) in enumerate(zip(channels, blocks)):
            a = arr[f'm{j}']
            a['op'] = OP_MESSAGE
            a['len'] = 22 + blk.shape[1]
            a['ch'] = cid
            a['seq'] = 0
            a['lt'] = lt
            a['pt'] = lt
            a['data'] = blk
            prefix.append(acc)
            acc += 31 + blk.shape[1]
        rowlen = dt.itemsize
        per_chunk = max(1, self.chunk_size // rowlen)
        k = 0
        while k < n:
            room = max(1, (self.chunk_size - self.chunk_len) // rowlen) if self.chunk_len else per_chunk
            m = min(room, n - k)
            base = self.chunk_len
            offs = base + np.arange(m, dtype=np.uint64) * np.uint64(rowlen)
            for j, cid in enumerate(channels):
                self._index(cid, lt[k:k + m], offs + np.uint64(prefix[j]))
                self.counts[cid] += m
            self._append(arr[k:k + m].tobytes(), int(lt[k:k + m].min()), int(lt[k:k + m].max()))
            k += m

    def _index(self, channel: int, times: np.ndarray, offsets: np.ndarray) -> None:
        self.index.setdefault(channel, []).append((times, offsets))

    def _append(self, data: bytes, t0: int, t1: int) -> None:
        self.parts.append(data)
        self.chunk_len += len(data)
        self.chunk_start = min(self.chunk_start, t0)
        self.chunk_end = max(self.chunk_end, t1)
        self.start = min(self.start, t0)
        self.end = max(self.end, t1)
        if self.chunk_len >= self.chunk_size:
            self._flush_chunk()

    def _compress(self, raw: bytes) -> bytes:
        if self.compression == 'zstd':
            z = _zstd()
            return z.compress(raw, level=self.zstd_level)
        if self.compression == 'lz4':
            import lz4.frame
            return lz4.frame.compress(raw)
        return raw

    def _flush_chunk(self) -> None:
        if not self.chunk_len:
            return
        raw = b''.join(self.parts)
        comp = self._compress(raw)
        body = (struct.pack('<QQQI', self.chunk_start, self.chunk_end, len(raw), zlib.crc32(raw))
                + _s(self.compression) + _U64.pack(len(comp)) + comp)
        chunk_start = self.fh.tell()
        self.fh.write(_record(OP_CHUNK, body))
        chunk_end = self.fh.tell()
        offsets = []
        for cid in sorted(self.index):
            t = np.concatenate([a for a, _ in self.index[cid]])
            o = np.concatenate([b for _, b in self.index[cid]])
            order = np.argsort(t, kind='stable')
            pairs = np.empty((len(t), 2), dtype='<u8')
            pairs[:, 0] = t[order]
            pairs[:, 1] = o[order]
            offsets.append((cid, self.fh.tell()))
            self.fh.write(_record(OP_MESSAGE_INDEX, _U16.pack(cid) + _U32.pack(pairs.nbytes) + pairs.tobytes()))
        index_len = self.fh.tell() - chunk_end
        omap = b''.join(struct.pack('<HQ', c, o) for c, o in offsets)
        self.chunk_indexes.append(_record(OP_CHUNK_INDEX, struct.pack(
            '<QQQQ', self.chunk_start, self.chunk_end, chunk_start, chunk_end - chunk_start)
            + _U32.pack(len(omap)) + omap + _U64.pack(index_len) + _s(self.compression)
            + struct.pack('<QQ', len(comp), len(raw))))
        self._reset_chunk()

    def close(self) -> None:
        self._flush_chunk()
        fh = self.fh
        meta_index = []
        for name, items in self.metadata:
            off = fh.tell()
            rec = _record(OP_METADATA, _s(name) + _smap(items))
            fh.write(rec)
            meta_index.append(_record(OP_METADATA_INDEX, struct.pack('<QQ', off, len(rec)) + _s(name)))
        fh.write(_record(OP_DATA_END, _U32.pack(0)))
        summary_start = fh.tell()
        groups = []
        for op, recs in ((OP_SCHEMA, self.schemas), (OP_CHANNEL, self.channel_records),
                         (OP_CHUNK_INDEX, self.chunk_indexes), (OP_METADATA_INDEX, meta_index)):
            if recs:
                start = fh.tell()
                for r in recs:
                    fh.write(r)
                groups.append((op, start, fh.tell() - start))
        start = fh.tell()
        total = sum(self.counts.values())
        cmap = b''.join(struct.pack('<HQ', c, n) for c, n in sorted(self.counts.items()))
        fh.write(_record(OP_STATISTICS, struct.pack(
            '<QHIIII', total, len(self.schemas), len(self.channel_records), 0, len(self.metadata),
            len(self.chunk_indexes)) + struct.pack('<QQ', self.start if total else 0, self.end)
            + _U32.pack(len(cmap)) + cmap))
        groups.append((OP_STATISTICS, start, fh.tell() - start))
        offset_start = fh.tell()
        for op, s, ln in groups:
            fh.write(_record(OP_SUMMARY_OFFSET, struct.pack('<BQQ', op, s, ln)))
        fh.write(_record(OP_FOOTER, struct.pack('<QQI', summary_start, offset_start, 0)))
        fh.write(MAGIC)
        fh.close()

    def abort(self) -> None:
        """Write what is buffered and close without a summary (the linear reader still reads it)."""
        try:
            self._flush_chunk()
        finally:
            self.fh.close()
