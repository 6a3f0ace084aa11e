"""Batch CDR decoding and encoding with numpy, driven by the message definitions.

Messages of one topic nearly always share their byte layout (the same frame_id, the same array
lengths), so the fields of thousands of messages can be read or written as strided numpy
columns at once. The layout of a message is found by walking its definition over its bytes
(ROS 2 CDR: 4-byte encapsulation header, every primitive aligned to its size counted from the
end of that header, strings and sequences preceded by a uint32 length). Messages whose bytes
have the same length and the same value in every length field (and the same key strings, for
``name[key]`` selections) provably share that layout; every other message is walked, or decoded
with rosbags, on its own. Tests check both directions against rosbags byte for byte.

Field paths: dotted field names; an integer part indexes an array or sequence
(``orientation_covariance.0`` or ``orientation_covariance[0]``); ``name[key]`` picks the element of
a sequence of messages whose first string field equals ``key`` (``parameters[h].value``,
``sensors[ay_front].innovation``).
"""
from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import FieldPathError, MessageDecodeError

NAME, BASE, ARRAY, SEQUENCE = 2, 1, 3, 4        # rosbags Nodetype values
PRIMITIVES: dict[str, tuple[str, int]] = {
    'bool': ('u1', 1), 'byte': ('u1', 1), 'octet': ('u1', 1), 'char': ('u1', 1), 'uint8': ('u1', 1),
    'int8': ('i1', 1), 'int16': ('i2', 2), 'uint16': ('u2', 2), 'int32': ('i4', 4), 'uint32': ('u4', 4),
    'int64': ('i8', 8), 'uint64': ('u8', 8), 'float32': ('f4', 4), 'float64': ('f8', 8),
}
_PART = re.compile(r'([^.\[\]]+)((?:\[[^\]]*\])*)')


class CdrError(ValueError):
    """Bytes that do not fit the definition (short, bad encapsulation, unsupported type)."""


# -- paths --------------------------------------------------------------------------------------
def parse_path(path: str) -> list[str | int | tuple[str]]:
    """``a.b[2].c[key]`` -> ['a', 'b', 2, 'c', ('key',)]; an all-digit part is an index."""
    if not isinstance(path, str) or not path.strip():
        raise FieldPathError(f'empty field path {path!r}')
    out: list[str | int | tuple[str]] = []
    for token in path.strip().split('.'):
        m = _PART.fullmatch(token)
        if not m:
            raise FieldPathError(f'malformed field path {path!r} (at {token!r})')
        name, brackets = m.group(1), m.group(2)
        out.append(int(name) if name.isdigit() else name)
        for b in re.findall(r'\[([^\]]*)\]', brackets):
            b = b.strip()
            if not b:
                raise FieldPathError(f'malformed field path {path!r}: empty []')
            out.append(int(b) if b.lstrip('-').isdigit() else (b,))
    return out


def _fields(store: Any, typename: str) -> list[tuple[str, tuple]]:
    try:
        return store.fielddefs[typename][1]
    except KeyError:
        raise FieldPathError(f'type {typename} is not defined (no embedded definition, not installed)') from None


def _describe(store: Any, desc: tuple) -> str:
    node, detail = desc
    if node == BASE:
        return detail[0]
    if node == NAME:
        return detail
    (sub, n) = detail
    inner = _describe(store, sub)
    return f'{inner}[{n}]' if node == ARRAY else f'{inner}[]'


def list_fields(store: Any, typename: str, numeric_only: bool = True, prefix: str = '',
                max_items: int = 4, depth: int = 0) -> list[str]:
    """Field paths of a type (arrays shown with index 0..n-1 up to ``max_items``)."""
    out: list[str] = []
    if depth > 12:
        return out
    for name, desc in _fields(store, typename):
        path = f'{prefix}{name}'
        node, detail = desc
        if node == BASE:
            if not numeric_only or detail[0] in PRIMITIVES:
                out.append(path)
        elif node == NAME:
            out += list_fields(store, detail, numeric_only, path + '.', max_items, depth + 1)
        else:
            (sub, n) = detail
            count = n if node == ARRAY else 0
            if sub[0] == BASE:
                if not numeric_only or sub[1][0] in PRIMITIVES:
                    out.append(f'{path}[0..{count - 1}]' if count else f'{path}[i]')
            else:
                out += list_fields(store, sub[1], numeric_only, f'{path}[i].', max_items, depth + 1)
    return out


@dataclass(frozen=True)
class Resolved:
    """A field path checked against a definition: ``steps`` as in :func:`parse_path`, the
    primitive type at its end and the sequence element keys it selects by name."""

    path: str
    steps: tuple
    primitive: str


def resolve(store: Any, typename: str, path: str, numeric: bool = True) -> Resolved:
    """Check ``path`` against the definition of ``typename``; errors name the fields there are."""
    steps = parse_path(path)
    desc: tuple = (NAME, typename)
    done: list[str] = []
    for step in steps:
        node, detail = desc
        where = '.'.join(done) or typename
        if node == NAME:
            fields = dict(_fields(store, detail))
            if not isinstance(step, str) or step not in fields:
                raise FieldPathError(
                    f'{typename}: no field {_fmt(step)!r} in {where} ({detail}); its fields: '
                    f'{", ".join(f"{k} ({_describe(store, v)})" for k, v in fields.items())}')
            desc = fields[step]
        elif node in (ARRAY, SEQUENCE):
            (sub, n) = detail
            if isinstance(step, int):
                if step < 0 or (node == ARRAY and step >= n):
                    raise FieldPathError(f'{typename}: index {step} out of range for {where} '
                                         f'({_describe(store, desc)})')
            elif isinstance(step, tuple):
                if sub[0] != NAME or not any(d[0] == BASE and d[1][0] == 'string' for _, d in _fields(store, sub[1])):
                    raise FieldPathError(f'{typename}: {where}[{step[0]}] selects by name, but {where} is '
                                         f'{_describe(store, desc)}, not a sequence of messages with a string field')
            else:
                raise FieldPathError(f'{typename}: {where} is an array ({_describe(store, desc)}); give an index '
                                     f'({where}.0) or, for messages with a name, {where}[name]')
            desc = sub
        else:
            raise FieldPathError(f'{typename}: {where} is a {detail[0]}, it has no field {_fmt(step)!r}')
        done.append(_fmt(step))
    node, detail = desc
    if node != BASE:
        what = (f'a message ({detail}) with fields {", ".join(k for k, _ in _fields(store, detail))}'
                if node == NAME else f'an array ({_describe(store, desc)}); add an index')
        raise FieldPathError(f'{typename}: {path!r} is {what}; give a numeric field')
    if numeric and detail[0] not in PRIMITIVES:
        raise FieldPathError(f'{typename}: {path!r} is a {detail[0]}, not a number')
    return Resolved(path, tuple(steps), detail[0])


def _fmt(step: Any) -> str:
    return f'[{step[0]}]' if isinstance(step, tuple) else str(step)


def header_paths(store: Any, typename: str) -> tuple[str, str] | None:
    """('header.stamp.sec', 'header.stamp.nanosec') when the type has a std_msgs Header."""
    fields = dict(_fields(store, typename))
    h = fields.get('header')
    if h and h[0] == NAME:
        sub = dict(_fields(store, h[1]))
        st = sub.get('stamp')
        if st and st[0] == NAME:
            tf = dict(_fields(store, st[1]))
            if 'sec' in tf and 'nanosec' in tf:
                return 'header.stamp.sec', 'header.stamp.nanosec'
    return None


# -- layout walking -----------------------------------------------------------------------------
@dataclass
class Layout:
    """Where everything of one message's bytes is. ``leaves``: path -> (primitive, offset, count)
    with count None for a scalar; strings: ('string', offset of the text, byte length).
    ``lengths``: (offset, value) of every uint32 length field; ``size``: bytes walked."""

    leaves: dict[str, tuple[str, int, int | None]]
    lengths: list[tuple[int, int]]
    size: int
    endian: str
    firststr: dict[str, str]             # sequence-element prefix -> its first string field name


def walk(store: Any, typename: str, data: bytes | memoryview) -> Layout:
    """Walk ``data`` (one serialised message) along the definition of ``typename``."""
    buf = memoryview(data)
    if len(buf) < 4:
        raise CdrError(f'{len(buf)} bytes: shorter than the CDR header')
    if buf[0] != 0 or buf[1] not in (0, 1):
        raise CdrError(f'unsupported CDR encapsulation {bytes(buf[:2]).hex()} (plain CDR expected)')
    endian = '<' if buf[1] == 1 else '>'
    walker = _Walker(store, buf, endian)
    size = walker.message(typename, 4, '', 0)
    return Layout(walker.leaves, walker.lengths, size, endian, walker.firststr)


class _Walker:
    """The state of one :func:`walk`: the message's bytes and the layout found so far. Positions
    count from the start of the bytes; alignment counts from the end of the 4-byte header."""

    def __init__(self, store: Any, buf: memoryview, endian: str) -> None:
        self.store = store
        self.buf = buf
        self.n = len(buf)
        self.u32 = np.dtype(endian + 'u4')
        self.leaves: dict[str, tuple[str, int, int | None]] = {}
        self.lengths: list[tuple[int, int]] = []
        self.firststr: dict[str, str] = {}

    @staticmethod
    def align(pos: int, a: int) -> int:
        return pos + (-(pos - 4)) % a

    def read_len(self, pos: int) -> tuple[int, int]:
        """A uint32 length field at ``pos`` (aligned): (position after it, its value)."""
        pos = self.align(pos, 4)
        if pos + 4 > self.n:
            raise CdrError(f'message ends at byte {self.n}, a length field needs {pos + 4}')
        value = int(np.frombuffer(self.buf[pos:pos + 4], self.u32)[0])
        self.lengths.append((pos, value))
        return pos + 4, value

    def string(self, pos: int, path: str) -> int:
        pos, ln = self.read_len(pos)
        if ln < 1 or pos + ln > self.n:
            raise CdrError(f'string {path} of {ln} bytes at {pos} does not fit the {self.n}-byte message')
        self.leaves[path] = ('string', pos, ln - 1)
        return pos + ln

    def primitive(self, prim: str, pos: int, path: str) -> int:
        """A scalar field of a primitive type (or a string) at ``pos``: the position after it."""
        if prim == 'string':
            return self.string(pos, path)
        if prim not in PRIMITIVES:
            raise CdrError(f'unsupported type {prim} at {path}')
        _, size = PRIMITIVES[prim]
        pos = self.align(pos, size)
        if pos + size > self.n:
            raise CdrError(f'field {path} needs bytes up to {pos + size}, message has {self.n}')
        self.leaves[path] = (prim, pos, None)
        return pos + size

    def elements(self, sub: tuple, count: int, pos: int, path: str, depth: int) -> int:
        """``count`` elements of type ``sub`` (an array, or a sequence after its length)."""
        node, detail = sub
        if node == BASE:
            prim = detail[0]
            if prim == 'string':
                for i in range(count):
                    pos = self.string(pos, f'{path}.{i}')
                return pos
            if prim not in PRIMITIVES:
                raise CdrError(f'unsupported type {prim} at {path}')
            _, size = PRIMITIVES[prim]
            if count:
                pos = self.align(pos, size)
            end = pos + size * count
            if end > self.n:
                raise CdrError(f'array {path} needs bytes up to {end}, message has {self.n}')
            self.leaves[path] = (prim, pos, count)
            return end
        if node == NAME:
            for name, d in _fields(self.store, detail):
                if d[0] == BASE and d[1][0] == 'string':
                    self.firststr[path] = name
                    break
            for i in range(count):
                pos = self.message(detail, pos, f'{path}.{i}.', depth + 1)
            return pos
        raise CdrError(f'nested arrays are not supported ({path})')

    def message(self, tname: str, pos: int, prefix: str, depth: int) -> int:
        """The fields of a message of type ``tname`` from ``pos``: the position after them."""
        if depth > 32:
            raise CdrError('message definitions nest too deeply')
        for name, desc in _fields(self.store, tname):
            path = prefix + name
            node, detail = desc
            if node == BASE:
                pos = self.primitive(detail[0], pos, path)
            elif node == NAME:
                pos = self.message(detail, pos, path + '.', depth)
            elif node == ARRAY:
                sub, count = detail
                pos = self.elements(sub, count, pos, path, depth)
            else:
                sub, _bound = detail
                pos, count = self.read_len(pos)
                if count > self.n:
                    raise CdrError(f'sequence {path} claims {count} elements in a {self.n}-byte message')
                pos = self.elements(sub, count, pos, path, depth)
        return pos


def locate(layout: Layout, resolved: Resolved, raw: bytes | memoryview) -> tuple[str | None, int, list[tuple[int, bytes]]]:
    """(primitive, byte offset, key strings to verify) of a resolved path in a walked message;
    primitive None when the path is absent from this message (an index beyond a sequence's
    length, a name no element has)."""
    prefix = ''
    keys: list[tuple[int, bytes]] = []
    steps = resolved.steps
    for i, step in enumerate(steps):
        last = i == len(steps) - 1
        if isinstance(step, str):
            prefix = f'{prefix}{step}'
        elif isinstance(step, int):
            if last and prefix in layout.leaves and layout.leaves[prefix][2] is not None:
                prim, off, count = layout.leaves[prefix]
                if step >= count:
                    return None, -1, keys
                return prim, off + step * PRIMITIVES[prim][1], keys
            prefix = f'{prefix}.{step}'
        else:
            key = step[0]
            field = layout.firststr.get(prefix)
            j = 0
            found = None
            while field is not None and f'{prefix}.{j}.{field}' in layout.leaves:
                _, off, ln = layout.leaves[f'{prefix}.{j}.{field}']
                if bytes(raw[off:off + ln]).decode('utf-8', 'replace') == key:
                    found = j
                    keys.append((off - 4, bytes(raw[off - 4:off + ln])))
                    break
                j += 1
            if found is None:
                # absent here: messages with the very same names lack it too
                j = 0
                while field is not None and f'{prefix}.{j}.{field}' in layout.leaves:
                    _, off, ln = layout.leaves[f'{prefix}.{j}.{field}']
                    keys.append((off - 4, bytes(raw[off - 4:off + ln])))
                    j += 1
                return None, -1, keys
            prefix = f'{prefix}.{found}'
        if not last and not isinstance(steps[i + 1], (int, tuple)):
            prefix += '.'
    leaf = layout.leaves.get(prefix)
    if leaf is None or leaf[2] is not None or leaf[0] == 'string':
        return None, -1, keys
    return leaf[0], leaf[1], keys


# -- slow path: one message through rosbags ----------------------------------------------------
def _get(obj: Any, steps: Sequence) -> Any:
    for step in steps:
        if isinstance(step, str):
            obj = getattr(obj, step)
        elif isinstance(step, int):
            obj = obj[step]
        else:
            key = step[0]
            for el in obj:
                name = next((getattr(el, f) for f in el.__dataclass_fields__ if isinstance(getattr(el, f), str)), None)
                if name == key:
                    obj = el
                    break
            else:
                raise KeyError(f'no element named {key!r}')
    return obj


def decode_one(store: Any, typename: str, raw: bytes, paths: Sequence[Resolved]) -> list[float]:
    msg = store.deserialize_cdr(raw, typename)
    out = []
    for r in paths:
        try:
            out.append(float(_get(msg, r.steps)))
        except (KeyError, IndexError, AttributeError):
            out.append(math.nan)
    return out


# -- batch decoding -----------------------------------------------------------------------------
class BatchDecoder:
    """Numeric fields (as float64 columns) and header stamps of many messages of one type."""

    def __init__(self, store: Any, typename: str, paths: Sequence[str], with_stamp: bool = False) -> None:
        self.store = store
        self.typename = typename
        self.resolved = [resolve(store, typename, p) for p in paths]
        self.stamp_paths = None
        if with_stamp:
            hp = header_paths(store, typename)
            if hp:
                self.stamp_paths = [resolve(store, typename, hp[0]), resolve(store, typename, hp[1])]
        self.slow = 0                 # messages decoded one by one
        self.failed: list[tuple[int, str]] = []   # (index, reason) of undecodable messages

    def decode(self, datas: Sequence[bytes]) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
        """(values (n, len(paths)) float64 (NaN where a key is absent), stamps int64 or None,
        ok (n,) bool: False for messages that could not be decoded)."""
        n = len(datas)
        npath = len(self.resolved)
        values = np.full((n, npath), np.nan)
        stamps = np.zeros(n, dtype=np.int64) if self.stamp_paths else None
        ok = np.zeros(n, dtype=bool)
        lengths = np.fromiter(map(len, datas), dtype=np.int64, count=n)
        remaining = np.arange(n)
        allpaths = self.resolved + (self.stamp_paths or [])
        while remaining.size:
            f = int(remaining[0])
            raw = datas[f]
            try:
                lay = walk(self.store, self.typename, raw)
                spots = []
                keys: list[tuple[int, bytes]] = []
                for r in allpaths:
                    prim, off, k = locate(lay, r, raw)
                    spots.append((prim, off))
                    keys += k
            except CdrError as exc:
                self._one(datas, f, values, stamps, ok, str(exc))
                remaining = remaining[1:]
                continue
            L = int(lengths[f])
            same = remaining[lengths[remaining] == L]
            if same.size == 1:
                rows = np.frombuffer(raw, np.uint8).reshape(1, L)
            else:
                rows = np.frombuffer(b''.join([datas[i] for i in same]), np.uint8).reshape(same.size, L)
            good = (rows[:, 0] == raw[0]) & (rows[:, 1] == raw[1])
            u32 = np.dtype(lay.endian + 'u4')
            for off, val in lay.lengths:
                good &= _col(rows, off, u32) == val
            for off, b in keys:
                good &= np.all(rows[:, off:off + len(b)] == np.frombuffer(b, np.uint8), axis=1)
            sel = same[good]
            sub = rows[good] if not good.all() else rows
            for j, (prim, off) in enumerate(spots[:npath]):
                if prim is not None:
                    values[sel, j] = _col(sub, off, np.dtype(lay.endian + PRIMITIVES[prim][0]))
            if self.stamp_paths:
                (p1, o1), (p2, o2) = spots[npath:]
                if p1 is not None and p2 is not None:
                    sec = _col(sub, o1, np.dtype(lay.endian + PRIMITIVES[p1][0])).astype(np.int64)
                    ns = _col(sub, o2, np.dtype(lay.endian + PRIMITIVES[p2][0])).astype(np.int64)
                    stamps[sel] = sec * 1_000_000_000 + ns
            ok[sel] = True
            if good.all() and same.size == remaining.size:
                break
            keep = np.ones(n, dtype=bool)
            keep[sel] = False
            remaining = remaining[keep[remaining]]
        return values, stamps, ok

    def _one(self, datas, i, values, stamps, ok, reason) -> None:
        """A message the walker cannot lay out: let rosbags decode it (or count it as failed)."""
        self.slow += 1
        try:
            allp = self.resolved + (self.stamp_paths or [])
            vals = decode_one(self.store, self.typename, bytes(datas[i]), allp)
        except Exception as exc:   # noqa: BLE001 - any failure of a damaged message
            self.failed.append((i, f'{reason}; rosbags: {exc}'))
            return
        npath = len(self.resolved)
        values[i] = vals[:npath]
        if self.stamp_paths:
            stamps[i] = int(vals[npath]) * 1_000_000_000 + int(vals[npath + 1])
        ok[i] = True


def _col(rows: np.ndarray, off: int, dtype: np.dtype) -> np.ndarray:
    """Column of one primitive at byte ``off`` of every row (no copy of the rows)."""
    m, L = rows.shape
    if not rows.flags.c_contiguous:
        rows = np.ascontiguousarray(rows)
    return np.ndarray((m,), dtype=dtype, buffer=rows, offset=off, strides=(L,))


def raise_if_all_failed(decoder: BatchDecoder, topic: str, n: int) -> None:
    if n and len(decoder.failed) == n:
        i, why = decoder.failed[0]
        raise MessageDecodeError(f'{topic}: none of its {n} messages decode as {decoder.typename} '
                                 f'(first: message {i}: {why})')


# -- batch encoding -----------------------------------------------------------------------------
def to_rosbags(store: Any, typename: str, d: Mapping[str, Any]) -> Any:
    """A rosbags message object from a plain dict mirroring the .msg fields."""
    cls = store.types[typename]
    kw = {}
    for name, (node, detail) in _fields(store, typename):
        v = d[name]
        if node == NAME:
            kw[name] = to_rosbags(store, detail, v)
        elif node == BASE:
            kw[name] = v
        else:
            (sub, _n) = detail
            if sub[0] == BASE:
                prim = sub[1][0]
                kw[name] = list(v) if prim == 'string' else np.asarray(
                    v, dtype=bool if prim == 'bool' else np.dtype(PRIMITIVES[prim][0]))
            else:
                kw[name] = [to_rosbags(store, sub[1], x) for x in v]
    return cls(**kw)


class BatchEncoder:
    """Serialise many plain-dict messages of one type whose strings and array lengths equal
    those of a template message; others are serialised one by one with rosbags."""

    def __init__(self, store: Any, typename: str, template: Mapping[str, Any]) -> None:
        self.store = store
        self.typename = typename
        self.template_bytes = bytes(store.serialize_cdr(to_rosbags(store, typename, template), typename))
        self.size = len(self.template_bytes)
        self.template_row = np.frombuffer(self.template_bytes, np.uint8)
        lay = walk(store, typename, self.template_bytes)
        sig: list[str] = []
        vals: list[str] = []
        self.leaves: list[tuple[int, np.dtype, int | None, int]] = []   # offset, dtype, count, column
        self.leaf_keys: list[tuple] = []          # where each leaf is in a message dict
        col = 0

        def gen(tname: str, expr: str, prefix: str, keys: tuple) -> None:
            nonlocal col
            for name, (node, detail) in _fields(store, tname):
                e = f'{expr}[{name!r}]'
                path = prefix + name
                if node == BASE:
                    if detail[0] == 'string':
                        sig.append(e)
                    else:
                        prim, off, _ = lay.leaves[path]
                        vals.append(e)
                        self.leaves.append((off, np.dtype('<' + PRIMITIVES[prim][0]), None, col))
                        self.leaf_keys.append((*keys, name))
                        col += 1
                elif node == NAME:
                    gen(detail, e, path + '.', (*keys, name))
                else:
                    (sub, _n) = detail
                    count = len(_get_dict(template, path))
                    sig.append(f'len({e})')
                    if sub[0] == BASE:
                        if sub[1][0] == 'string':
                            sig.append(f'tuple({e})')
                        elif count:
                            prim, off, cnt = lay.leaves[path]
                            vals.append(f'*{e}')
                            self.leaves.append((off, np.dtype('<' + PRIMITIVES[prim][0]), cnt, col))
                            self.leaf_keys.append((*keys, name))
                            col += cnt
                    else:
                        for i in range(count):
                            gen(sub[1], f'{e}[{i}]', f'{path}.{i}.', (*keys, name, i))

        gen(typename, 'm', '', ())
        self.ncols = col
        ns: dict[str, Any] = {}
        exec(f'def signature(m):\n    return ({", ".join(sig)},)\n'                 # noqa: S102 - generated
             f'def values(m):\n    return ({", ".join(vals)},)\n', ns)
        self._signature = ns['signature']
        self._values = ns['values']
        self.template_signature = self._signature(template)

    def encode(self, msgs: Sequence[Mapping[str, Any]]) -> tuple[np.ndarray, dict[int, bytes]]:
        """Rows (n, size) uint8 of the messages that fit the template, and {index: bytes} of
        those serialised on their own (their row is left as the template)."""
        n = len(msgs)
        rows = np.empty((n, self.size), dtype=np.uint8)
        rows[:] = self.template_row
        vals = []
        own: dict[int, bytes] = {}
        tsig = self.template_signature
        sigf, valf = self._signature, self._values
        for i, m in enumerate(msgs):
            try:
                fits = sigf(m) == tsig
            except (KeyError, IndexError, TypeError):
                fits = False
            if fits:
                vals.append(valf(m))
            else:
                own[i] = bytes(self.store.serialize_cdr(to_rosbags(self.store, self.typename, m), self.typename))
                vals.append((0.0,) * self.ncols)
        if n and self.ncols:
            V = np.array(vals, dtype=np.float64).reshape(n, self.ncols)
            for off, dtype, count, c in self.leaves:
                if count is None:
                    _col(rows, off, dtype)[...] = V[:, c].astype(dtype)
                else:
                    view = np.ndarray((n, count), dtype=dtype, buffer=rows, offset=off,
                                      strides=(self.size, dtype.itemsize))
                    view[...] = V[:, c:c + count].astype(dtype)
        return rows, own

    @classmethod
    def for_columns(cls, store: Any, typename: str, columns: Mapping[str, Any]) -> BatchEncoder:
        """An encoder for :meth:`encode_columns`, its template the first row of ``columns``."""
        return cls(store, typename, _first_row(columns))

    def encode_columns(self, columns: Mapping[str, Any], n: int) -> np.ndarray:
        """Rows (n, size) uint8 of n messages given column-wise: the message dict with, at every
        numeric field, an (n,) array (or a scalar shared by all rows) and at every numeric array
        an (n, count) array; strings and the number of elements of sequences are those of the
        template (shared by all rows). The bytes equal :meth:`encode` of the row dicts (values
        are converted to the field's type as there)."""
        rows = np.empty((n, self.size), dtype=np.uint8)
        rows[:] = self.template_row
        if not n:
            return rows
        for (off, dtype, count, _c), keys in zip(self.leaves, self.leaf_keys):
            v = columns
            for k in keys:
                v = v[k]
            v = np.asarray(v)
            if v.dtype != dtype:
                v = v.astype(dtype)
            if count is None:
                _col(rows, off, dtype)[...] = v
            else:
                np.ndarray((n, count), dtype=dtype, buffer=rows, offset=off,
                           strides=(self.size, dtype.itemsize))[...] = v
        return rows

    def encode_bytes(self, msgs: Sequence[Mapping[str, Any]]) -> list[bytes]:
        rows, own = self.encode(msgs)
        return [own[i] if i in own else rows[i].tobytes() for i in range(len(msgs))]


def _first_row(v: Any) -> Any:
    """Row 0 of a column-wise message (see ``BatchEncoder.encode_columns``) as a plain dict."""
    if isinstance(v, Mapping):
        return {k: _first_row(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_first_row(x) for x in v]
    if isinstance(v, np.ndarray):
        return v[0].tolist() if v.ndim else v.item()
    return v


def _get_dict(d: Mapping[str, Any], path: str) -> Any:
    obj: Any = d
    for part in path.split('.'):
        obj = obj[int(part)] if part.isdigit() else obj[part]
    return obj
