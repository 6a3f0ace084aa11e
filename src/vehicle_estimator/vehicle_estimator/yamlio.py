"""Reading and writing the project's YAML files: one place for the error messages and for the
atomic write (temporary file in the same folder, flushed to disk, then renamed over the old one,
so a crash at any moment leaves the old or the new file, never a partial one).

Every user file (configuration, noise matrices, mapping, learned parameters, monitor settings)
is read with ``Loader``, a ``yaml.SafeLoader`` that

* refuses anchors and aliases (``&name`` / ``*name``): a few lines of them expand to a
  structure of billions of nodes ("billion laughs") that exhausts the memory as soon as anything
  walks or prints it; none of the project's files needs them;
* reads exponent literals without a dot (``1e9``, ``-2E-3``) as numbers: YAML 1.1, which PyYAML
  implements, makes them strings;
* refuses an integer beyond +-2^63 (``MAX_INT``) and a finite-looking number that overflows to
  infinity (``1e400``): no value of these files is that large, and such numbers crash
  conversions later on (``float(10**400)``; Python refuses to parse integers of more than 4300
  digits at all); ``.inf`` and ``.nan`` written as such stay numbers, refused where a finite
  value is needed;
* refuses documents over ``MAX_BYTES`` and nesting deeper than ``MAX_DEPTH``.

Problems are raised as the caller's error class with a one-line message that names the file.
``brief`` and ``names`` put a value or a list of keys of unknown size into a message.
"""
from __future__ import annotations

import math
import os
import re
import reprlib
import tempfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import yaml
from yaml.composer import ComposerError
from yaml.constructor import ConstructorError

#: the largest file read (bytes); the project's files are a few KiB
MAX_BYTES = 1 << 20
#: the deepest nesting of mappings and lists in a file
MAX_DEPTH = 32
#: integers must lie within +-MAX_INT (int64)
MAX_INT = 2 ** 63 - 1
#: 1e9, -2E-3, 1.5e3, .5e-3: the numbers YAML 1.2 reads as floats and YAML 1.1 as strings
EXPONENT_FLOAT = re.compile(r'^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$')


class Loader(yaml.SafeLoader):
    """``yaml.SafeLoader`` without anchors and aliases, with exponent floats and bounded numbers
    and nesting (see the module)."""

    def __init__(self, stream: Any) -> None:
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        event = self.peek_event()
        if isinstance(event, yaml.AliasEvent) or getattr(event, 'anchor', None) is not None:
            raise ComposerError(None, None, 'anchors and aliases (&name, *name) are not allowed',
                                event.start_mark)
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                raise ComposerError(None, None, f'nested deeper than {MAX_DEPTH} levels', event.start_mark)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_yaml_int(self, node: Any) -> int:
        text = str(node.value)
        if len(text.replace('_', '')) > 70:        # 64 binary digits, a sign and a prefix
            raise ConstructorError(None, None, f'integer of {len(text)} characters is out of range, '
                                               f'beyond +-{MAX_INT}', node.start_mark)
        value = super().construct_yaml_int(node)
        if abs(value) > MAX_INT:
            raise ConstructorError(None, None, f'integer {text[:30]} is out of range, beyond +-{MAX_INT}',
                                   node.start_mark)
        return value

    def construct_yaml_float(self, node: Any) -> float:
        value = super().construct_yaml_float(node)
        text = str(node.value).replace('_', '').lower().lstrip('+-')
        if math.isinf(value) and text != '.inf':
            raise ConstructorError(None, None, f'number {brief(node.value, 40)} overflows to infinity', node.start_mark)
        return value


Loader.add_implicit_resolver('tag:yaml.org,2002:float', EXPONENT_FLOAT, list('-+0123456789.'))
Loader.add_constructor('tag:yaml.org,2002:int', Loader.construct_yaml_int)
Loader.add_constructor('tag:yaml.org,2002:float', Loader.construct_yaml_float)


def problem(exc: yaml.YAMLError) -> str:
    """A YAML error in one line: what, and where (line, column)."""
    if isinstance(exc, yaml.MarkedYAMLError):
        mark = exc.problem_mark or exc.context_mark
        what = ': '.join(p for p in (exc.context, exc.problem) if p) or type(exc).__name__
        where = f' (line {mark.line + 1}, column {mark.column + 1})' if mark is not None else ''
        return f'{_cut(" ".join(what.split()), 200)}{where}'
    return _cut(' '.join(str(exc).split()), 200)


def parse_yaml(text: str, source: str, error: type[Exception]) -> Any:
    """The content of the YAML document ``text`` (read with ``Loader``); ``error`` names
    ``source`` for what cannot be read."""
    if len(text) > MAX_BYTES:
        raise error(f'{source}: {len(text)} characters, more than the {MAX_BYTES} read')
    try:
        return yaml.load(text, Loader=Loader)     # noqa: S506 -- Loader is a SafeLoader
    except yaml.YAMLError as exc:
        raise error(f'{source}: not valid YAML: {problem(exc)}') from None
    except RecursionError:
        raise error(f'{source}: not valid YAML: nested too deeply') from None


def read_text(path: str | os.PathLike, what: str, error: type[Exception]) -> str:
    """The text of the file ``path`` (UTF-8, at most ``MAX_BYTES``); ``error`` names ``what``
    for a missing, unreadable, oversized or binary file."""
    path = Path(path)
    try:
        if not path.is_file():
            raise error(f'{what} {_cut(str(path), 200)!r} does not exist')
        with open(path, 'rb') as fh:
            data = fh.read(MAX_BYTES + 1)
    except (OSError, ValueError) as exc:              # ValueError: a NUL in the name
        if isinstance(exc, error):
            raise
        raise error(f'{_cut(str(path), 200)}: cannot read the {what}: '
                    f'{getattr(exc, "strerror", None) or exc}') from None
    if len(data) > MAX_BYTES:
        raise error(f'{path}: larger than {MAX_BYTES} bytes; not a {what}')
    try:
        return data.decode('utf-8')
    except UnicodeDecodeError as exc:
        raise error(f'{path}: not a {what} (not UTF-8 text: byte {exc.start})') from None


def read_yaml(path: str | os.PathLike, what: str, error: type[Exception]) -> Any:
    """The parsed content of ``path``; ``error`` names ``what`` for a missing or invalid file."""
    return parse_yaml(read_text(path, what, error), str(path), error)


# -- values of unknown size in messages ------------------------------------------------------
class _Brief(reprlib.Repr):
    def __init__(self) -> None:
        super().__init__()
        self.maxlevel = 2
        self.maxdict = self.maxlist = self.maxtuple = self.maxset = self.maxfrozenset = self.maxdeque = 4
        self.maxarray = 4
        self.maxstring = self.maxother = 60
        self.maxlong = 40

    def repr_int(self, x: int, level: int) -> str:
        if x.bit_length() > 128:              # repr of a huge int is slow, or refused (> 4300 digits)
            return f'<integer of about {int(x.bit_length() * 0.30103) + 1} digits>'
        return super().repr_int(x, level)

    def repr_instance(self, x: Any, level: int) -> str:
        try:
            return _cut(' '.join(repr(x).split()), self.maxother)
        except Exception:
            return f'<{type(x).__name__}>'


_BRIEF = _Brief()


def as_finite(value: Any) -> float:
    """``value`` as a float if it is a finite real number (an int beyond the float range is not),
    else NaN: the callers raise their own error, naming the key."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return math.nan
    try:
        x = float(value)
    except OverflowError:
        return math.nan
    return x if math.isfinite(x) else math.nan


def _cut(text: str, limit: int) -> str:
    return text if len(text) <= limit else text[:max(limit - 3, 0)] + '...'


def brief(value: Any, limit: int = 80) -> str:
    """``repr(value)`` cut to at most ``limit`` characters, without building the whole repr of a
    large value."""
    try:
        return _cut(_BRIEF.repr(value), limit)
    except Exception:
        return f'<{type(value).__name__}>'


def label(key: Any, limit: int = 60) -> str:
    """A key for a message: a short string as it is, anything else ``brief``."""
    return key if isinstance(key, str) and len(key) <= limit and key.isprintable() else brief(key, limit)


def names(keys: Iterable[Any], most: int = 10) -> str:
    """Keys joined with commas (``label`` each), at most ``most`` of them."""
    out, extra = [], 0
    for k in keys:
        if len(out) < most:
            out.append(label(k))
        else:
            extra += 1
    return ', '.join(out) + (f' and {extra} more' if extra else '')


def write_atomic(path: str | os.PathLike, data: Any, **dump_options: Any) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix='.tmp')
    try:
        with os.fdopen(fd, 'w') as fh:
            yaml.safe_dump(data, fh, sort_keys=False, **dump_options)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path
