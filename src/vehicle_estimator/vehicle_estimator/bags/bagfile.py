"""Bags on disk: a rosbag2 folder (metadata.yaml + MCAP or sqlite3 files) or a bare .mcap file.

:func:`open_bag` gives a :class:`Bag` with the topics it holds (name, type, count, embedded
definition); :meth:`Bag.read` returns the raw messages of chosen topics. :class:`OutputBag`
writes a rosbag2 folder (metadata.yaml version 8, one MCAP file) from numpy row blocks.
"""
from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from . import mcapio
from .errors import BagError, BagFormatError, BagNotFoundError, BagReadError, TopicNotFoundError
from .typestores import msgdef_of, reader_typestore

ROSBAG2_VERSION = 8


@dataclass
class TopicInfo:
    name: str
    type: str
    count: int | None                    # None when the bag has no index (truncated file)
    encoding: str = 'cdr'
    schema_encoding: str = 'ros2msg'
    schema: str = ''                     # embedded definition text ('' when none)


@dataclass
class TopicMessages:
    """Raw messages of one topic in file order."""

    topic: str
    type: str
    log_times: np.ndarray                # int64 ns
    datas: list[bytes]
    order: np.ndarray                    # global message number (file order across files)

    def __len__(self) -> int:
        return len(self.datas)


@dataclass
class ReadResult:
    topics: dict[str, TopicMessages]
    messages: int                         # messages of every topic read
    error: BagReadError | None = None     # set when a file ended early or is damaged
    bytes_read: int = 0


@dataclass
class Bag:
    path: Path
    files: list[Path]
    storage: str                          # 'mcap' or 'sqlite3'
    info: dict[str, Any] = field(default_factory=dict)   # rosbag2_bagfile_information
    custom_data: dict[str, str] = field(default_factory=dict)
    _topics: dict[str, TopicInfo] | None = None
    _readers: dict[Path, mcapio.McapReader] = field(default_factory=dict)
    _scan_cache: ReadResult | None = None
    _store: Any = None
    notes: list[str] = field(default_factory=list)

    # -- topics ---------------------------------------------------------------------------
    @property
    def topics(self) -> dict[str, TopicInfo]:
        if self._topics is None:
            self._topics = self._find_topics()
        return self._topics

    def _reader(self, f: Path) -> mcapio.McapReader:
        if f not in self._readers:
            data = None
            if f.suffix == '.zstd':
                data = mcapio.decompress(f.read_bytes(), 'zstd', 0)
            self._readers[f] = mcapio.McapReader(f, data)
        return self._readers[f]

    def _find_topics(self) -> dict[str, TopicInfo]:
        if self.storage == 'sqlite3':
            return self._sqlite_topics()
        out: dict[str, TopicInfo] = {}
        complete = True
        for f in self.files:
            r = self._reader(f)
            if not r.has_summary:
                complete = False
        if not complete:
            # no index: learn the channels by reading the whole bag once (kept for read())
            self.notes.append(f'{self.path}: no summary (index) at the end of the file: the recording was not '
                              f'closed properly; read record by record')
            self._scan_cache = self._scan(None)
        for f in self.files:
            r = self._reader(f)
            for cid, ch in sorted(r.channels.items()):
                sch = r.schemas.get(ch.schema_id)
                count = None if r.counts is None else r.counts.get(cid, 0)
                t = out.get(ch.topic)
                if t is None:
                    out[ch.topic] = TopicInfo(ch.topic, sch.name if sch else '', count, ch.message_encoding,
                                              sch.encoding if sch else '', sch.data if sch else '')
                elif t.count is not None and count is not None:
                    t.count += count
                else:
                    t.count = None
        if self._scan_cache is not None:
            for name, tm in self._scan_cache.topics.items():
                if name in out:
                    out[name].count = len(tm)
        return out

    def _sqlite_topics(self) -> dict[str, TopicInfo]:
        from rosbags.rosbag2 import Reader
        out = {}
        with Reader(self.path) as r:
            for c in r.connections:
                out[c.topic] = TopicInfo(c.topic, c.msgtype, c.msgcount, c.ext.serialization_format,
                                         'ros2msg' if c.msgdef.format.name == 'MSG' else 'ros2idl', c.msgdef.data)
        return out

    def describe(self) -> str:
        """One line per topic: name, type, count (for error messages and `bag-info`)."""
        lines = []
        for t in sorted(self.topics.values(), key=lambda t: t.name):
            n = '?' if t.count is None else str(t.count)
            lines.append(f'  {t.name}  [{t.type or "no schema"}]  {n} messages')
        return '\n'.join(lines) or '  (no topics)'

    def require(self, topics: Iterable[str]) -> None:
        missing = sorted({t for t in topics if t not in self.topics})
        if missing:
            raise TopicNotFoundError(f'{self.path}: topic(s) {", ".join(missing)} not in the bag; it contains:\n'
                                     + self.describe())
        bad = sorted({t for t in topics if self.topics[t].encoding != 'cdr'})
        if bad:
            raise BagFormatError(f'{self.path}: topic(s) {", ".join(bad)} are not CDR-encoded '
                                 f'({", ".join(self.topics[t].encoding for t in bad)}); only ROS 2 CDR is supported')

    @property
    def typestore(self) -> Any:
        """Types from the bag's embedded definitions (installed ones fill the gaps)."""
        if self._store is None:
            schemas = [(t.type, t.schema_encoding, t.schema) for t in self.topics.values() if t.type]
            self._store, _ = reader_typestore(schemas)
        return self._store

    # -- messages -------------------------------------------------------------------------
    def read(self, topics: Iterable[str] | None = None,
             sink: Callable[[dict[str, TopicMessages]], None] | None = None,
             batch_messages: int = 20000) -> ReadResult:
        """Raw messages of ``topics`` (None: every topic). Damage stops the read and is
        returned in ``error``, with every message before it kept. With ``sink`` the messages
        are handed over in batches of about ``batch_messages`` (at chunk boundaries; bounded
        memory) and the result holds only the counts."""
        wanted = None if topics is None else set(topics)
        if self._scan_cache is not None:
            res = self._scan_cache
            sel = {k: v for k, v in res.topics.items() if wanted is None or k in wanted}
            if sink is not None:
                sink(sel)
                sel = {}
            return ReadResult(sel, res.messages, res.error, res.bytes_read)
        if self.storage == 'sqlite3':
            res = self._sqlite_read(wanted)
            if sink is not None:
                sink(res.topics)
                res.topics = {}
            return res
        return self._scan(wanted, sink, batch_messages)

    def _scan(self, wanted: set[str] | None, sink: Callable[[dict[str, TopicMessages]], None] | None = None,
              batch_messages: int = 20000) -> ReadResult:
        per_topic: dict[str, list[tuple[list[int], list[bytes], list[int]]]] = {}
        types: dict[str, str] = {}
        total = 0
        number = 0
        nbytes = 0
        error = None
        unzip = mcapio._zstd().decompress if self.info.get('compression_mode') == 'message' else None

        def collect(r: mcapio.McapReader, res: mcapio.ScanResult, base: int) -> None:
            for cid, times in res.times.items():
                if not times:
                    continue
                ch = r.channels[cid]
                sch = r.schemas.get(ch.schema_id)
                types.setdefault(ch.topic, sch.name if sch else '')
                per_topic.setdefault(ch.topic, []).append((times, res.datas[cid], [base + o for o in res.order[cid]]))

        def merged() -> dict[str, TopicMessages]:
            out = {}
            for topic, parts in per_topic.items():
                datas = [d for p in parts for d in p[1]]
                if unzip is not None:
                    datas = [unzip(d) for d in datas]
                out[topic] = TopicMessages(topic, types[topic], np.array([t for p in parts for t in p[0]], np.int64),
                                           datas, np.array([o for p in parts for o in p[2]], np.int64))
            per_topic.clear()
            return out

        def handler(r: mcapio.McapReader, base: int) -> Callable[[mcapio.ScanResult], None]:
            def on_batch(b: mcapio.ScanResult) -> None:
                collect(r, b, base)
                sink(merged())
            return on_batch

        for f in self.files:
            r = self._reader(f)
            res = r.scan(wanted_topics=wanted, on_batch=None if sink is None else handler(r, number),
                         batch_messages=batch_messages)
            collect(r, res, number)
            number += res.messages
            total += res.messages
            nbytes += res.offset
            if res.error is not None:
                error = res.error
                break
        out = merged()
        if sink is not None:
            if out:
                sink(out)
            out = {}
        return ReadResult(out, total, error, nbytes)

    def _sqlite_read(self, wanted: set[str] | None) -> ReadResult:
        from rosbags.rosbag2 import Reader
        parts: dict[str, tuple[list[int], list[bytes], list[int]]] = {}
        types = {}
        n = 0
        with Reader(self.path) as r:
            conns = [c for c in r.connections if wanted is None or c.topic in wanted]
            for c in conns:
                types[c.topic] = c.msgtype
            for c, t, raw in r.messages(connections=conns):
                p = parts.setdefault(c.topic, ([], [], []))
                p[0].append(t)
                p[1].append(bytes(raw))
                p[2].append(n)
                n += 1
        out = {k: TopicMessages(k, types[k], np.array(v[0], np.int64), v[1], np.array(v[2], np.int64))
               for k, v in parts.items()}
        return ReadResult(out, n)


def open_bag(path: str | os.PathLike) -> Bag:
    """A rosbag2 folder (with metadata.yaml), a folder holding one .mcap, or an .mcap file."""
    p = Path(path)
    if not p.exists():
        raise BagNotFoundError(f'bag {str(p)!r} does not exist')
    if p.is_dir():
        meta = p / 'metadata.yaml'
        if meta.is_file():
            try:
                doc = yaml.safe_load(meta.read_text())
                info = doc['rosbag2_bagfile_information']
            except (yaml.YAMLError, KeyError, TypeError) as exc:
                raise BagFormatError(f'{meta}: not a rosbag2 metadata file ({exc})') from None
            storage = str(info.get('storage_identifier', 'mcap'))
            if storage not in ('mcap', 'sqlite3'):
                raise BagFormatError(f'{p}: unsupported storage {storage!r} (mcap or sqlite3)')
            files = [p / f for f in info.get('relative_file_paths') or []]
            missing = [str(f) for f in files if not f.is_file()]
            if missing:
                raise BagNotFoundError(f'{p}: metadata.yaml lists file(s) that do not exist: {", ".join(missing)}')
            if not files:
                raise BagFormatError(f'{meta}: no relative_file_paths')
            custom = {str(k): str(v) for k, v in (info.get('custom_data') or {}).items()}
            return Bag(p, files, storage, info, custom)
        mcaps = sorted(p.glob('*.mcap'))
        if len(mcaps) == 1:
            return _bare(mcaps[0])
        raise BagNotFoundError(f'{p}: no metadata.yaml and {len(mcaps)} .mcap files (expected a rosbag2 folder '
                               f'or one .mcap file)')
    if p.suffix in ('.db3',):
        return Bag(p.parent, [p], 'sqlite3')
    return _bare(p)


def _bare(f: Path) -> Bag:
    bag = Bag(f, [f], 'mcap')
    r = bag._reader(f)
    meta = r.metadata.get('rosbag2', {}).get('serialized_metadata')
    if meta is None and not r.has_summary:
        bag.topics   # noqa: B018 - the scan finds the metadata record of an unindexed file
        meta = r.metadata.get('rosbag2', {}).get('serialized_metadata')
    if meta:
        try:
            info = yaml.safe_load(meta) or {}
            bag.info = info.get('rosbag2_bagfile_information', info)
            bag.custom_data = {str(k): str(v) for k, v in (bag.info.get('custom_data') or {}).items()}
        except yaml.YAMLError:
            pass
    return bag


# -- writing ----------------------------------------------------------------------------------
class OutputBag:
    """A rosbag2 folder with one MCAP file, written from row blocks (see McapWriter)."""

    def __init__(self, path: str | os.PathLike, topics: Mapping[str, str], store: Any = None,
                 custom_data: Mapping[str, str] | None = None, compression: str = 'zstd',
                 chunk_size: int = 1 << 20) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f'output bag {self.path} exists already; remove it or choose another --out')
        self.path.mkdir(parents=True)
        self.file = self.path / f'{self.path.name}.mcap'
        self.writer = mcapio.McapWriter(self.file, compression=compression, chunk_size=chunk_size)
        self.topics = dict(topics)
        self.custom_data = dict(custom_data or {})
        self.channels: dict[str, int] = {}
        self.hashes: dict[str, str] = {}
        schemas: dict[str, int] = {}
        for topic, typ in self.topics.items():
            if typ not in schemas:
                text, h = msgdef_of(typ, store)
                schemas[typ] = self.writer.add_schema(typ, 'ros2msg', text)
                self.hashes[typ] = h
            self.channels[topic] = self.writer.add_channel(topic, schemas[typ], 'cdr', {'offered_qos_profiles': ''})
        self.closed = False

    def write_rows(self, topics: Sequence[str], stamps: np.ndarray, blocks: Sequence[np.ndarray]) -> None:
        self.writer.write_rows([self.channels[t] for t in topics], stamps, blocks)

    def write(self, topic: str, stamp: int, data: bytes) -> None:
        self.writer.write(self.channels[topic], stamp, data)

    def _info(self) -> dict[str, Any]:
        w = self.writer
        counts = {t: w.counts[c] for t, c in self.channels.items()}
        total = sum(counts.values())
        start = w.start if total else 0
        duration = max(0, w.end - w.start) if total else 0
        return {
            'version': ROSBAG2_VERSION,
            'storage_identifier': 'mcap',
            'relative_file_paths': [self.file.name],
            'duration': {'nanoseconds': int(duration)},
            'starting_time': {'nanoseconds_since_epoch': int(start)},
            'message_count': int(total),
            'topics_with_message_count': [
                {'topic_metadata': {'name': t, 'type': typ, 'serialization_format': 'cdr',
                                    'offered_qos_profiles': '', 'type_description_hash': self.hashes[typ]},
                 'message_count': int(counts[t])} for t, typ in self.topics.items()],
            'compression_format': '',
            'compression_mode': '',
            'files': [{'path': self.file.name, 'starting_time': {'nanoseconds_since_epoch': int(start)},
                       'duration': {'nanoseconds': int(duration)}, 'message_count': int(total)}],
            'custom_data': self.custom_data or None,
            'ros_distro': 'jazzy',
        }

    def close(self) -> None:
        if self.closed:
            return
        info = self._info()
        self.writer.add_metadata('rosbag2', {'serialized_metadata': yaml.safe_dump(info, sort_keys=True)})
        self.writer.close()
        text = yaml.safe_dump({'rosbag2_bagfile_information': info}, sort_keys=True)
        tmp = self.path / 'metadata.yaml.tmp'
        tmp.write_text(text)
        os.replace(tmp, self.path / 'metadata.yaml')
        self.closed = True

    def __enter__(self) -> OutputBag:
        return self

    def __exit__(self, exc_type: Any, *exc: Any) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def abort(self) -> None:
        """After an error: flush what was written and close the file (no summary, no metadata.yaml;
        the linear reader reads it)."""
        if not self.closed:
            self.writer.abort()
            self.closed = True


