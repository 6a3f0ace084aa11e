"""rosbags type stores: for writing (ROS 2 Jazzy + estimator_msgs) and for reading (built from the
message definitions a bag embeds, so types that are not installed decode)."""
from __future__ import annotations

import os
import sys
from collections.abc import Iterable
from functools import lru_cache
from pathlib import Path
from typing import Any

from .errors import SchemaError

PACKAGE = 'estimator_msgs'


def _candidate_dirs() -> list[Path]:
    prefixes = [Path(sys.prefix)] + [Path(p) for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    out = [prefix / 'share' / PACKAGE / 'msg' for prefix in prefixes]
    here = Path(__file__).resolve()
    # the source tree of this repository (editable install): src/estimator_msgs/msg
    out.append(here.parents[3] / PACKAGE / 'msg')
    # the copy this package installs (setup.py data_files), for where estimator_msgs is not
    # installed (pip): <prefix>/share/vehicle_estimator/estimator_msgs/msg, the prefix this module
    # is installed under being <prefix>/lib/pythonX.Y/site-packages/vehicle_estimator/bags
    if len(here.parents) > 5 and here.parents[2].name == 'site-packages':
        prefixes.append(here.parents[5])
    out += [prefix / 'share' / 'vehicle_estimator' / PACKAGE / 'msg' for prefix in prefixes]
    return list(dict.fromkeys(out))


@lru_cache(maxsize=1)
def estimator_msg_texts() -> dict[str, str]:
    """``{'estimator_msgs/msg/Name': .msg text}`` from the installed package or the source tree."""
    for d in _candidate_dirs():
        files = sorted(d.glob('*.msg')) if d.is_dir() else []
        if files:
            return {f'{PACKAGE}/msg/{p.stem}': p.read_text() for p in files}
    raise SchemaError(f'cannot find the {PACKAGE} message definitions (looked in '
                      f'{", ".join(str(d) for d in _candidate_dirs())}); run `make setup`')


@lru_cache(maxsize=1)
def writer_typestore() -> Any:
    """ROS 2 Jazzy standard types plus estimator_msgs (registered from the .msg text)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    for name, text in estimator_msg_texts().items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


#: The standard types the estimator's messages refer to (as in ROS 2 Jazzy).
_STD_MSGS = {
    'builtin_interfaces/msg/Time': 'int32 sec\nuint32 nanosec\n',
    'std_msgs/msg/Header': 'builtin_interfaces/Time stamp\nstring frame_id\n',
}


@lru_cache(maxsize=1)
def estimator_typestore() -> Any:
    """estimator_msgs and the two standard types they use, without the whole Jazzy store
    (whose import costs about 0.1 s): what the replay writes. Definitions, and so the embedded
    schemas and type hashes, equal those of :func:`writer_typestore` (tested)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    store = get_typestore(Stores.EMPTY)
    types: dict[str, Any] = {}
    for name, text in {**_STD_MSGS, **estimator_msg_texts()}.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


def parse_schema(typename: str, encoding: str, data: str) -> dict[str, Any]:
    """Types of one embedded definition (``ros2msg``: concatenated .msg text; ``ros2idl``)."""
    from rosbags.typesys import get_types_from_idl, get_types_from_msg
    try:
        if encoding == 'ros2idl':
            return dict(get_types_from_idl(data))
        if encoding in ('ros2msg', ''):
            return dict(get_types_from_msg(data, typename))
    except Exception as exc:   # rosbags raises its own parse errors
        raise SchemaError(f'cannot parse the embedded definition of {typename} ({encoding}): {exc}') from None
    raise SchemaError(f'{typename}: unsupported schema encoding {encoding!r} (expected ros2msg or ros2idl)')


def reader_typestore(schemas: Iterable[tuple[str, str, str]], fallback: bool = True) -> tuple[Any, dict[str, str]]:
    """A type store with every type defined by ``schemas`` (typename, encoding, text).

    Types without an embedded definition are taken from the Jazzy standard types and
    estimator_msgs when ``fallback``. Returns the store and, per type name, a note of where its
    definition came from (``bag`` or ``installed``)."""
    from rosbags.typesys import Stores, get_typestore
    merged: dict[str, Any] = {}
    for typename, encoding, data in schemas:
        if not data:
            continue
        for name, fields in parse_schema(typename, encoding, data).items():
            if name in merged and merged[name] != fields:
                raise SchemaError(f'conflicting embedded definitions of {name} (in the schema of {typename} '
                                  f'and an earlier one)')
            merged[name] = fields
    origin = dict.fromkeys(merged, 'bag')
    if fallback:
        # installed definitions for what the bag references but does not define (and for
        # topics without an embedded definition), with everything those reference in turn
        todo = [t for t, _, data in schemas if not data and t not in merged]
        todo += [r for f in merged.values() for r in _references(f) if r not in merged]
        std = writer_typestore() if todo else None
        while todo:
            name = todo.pop()
            if name in merged or name not in std.fielddefs:
                continue
            merged[name] = std.fielddefs[name]
            origin[name] = 'installed'
            todo += [r for r in _references(merged[name]) if r not in merged]
    store = get_typestore(Stores.EMPTY)
    try:
        store.register(merged)
    except Exception as exc:
        raise SchemaError(f'cannot register the bag\'s message definitions: {exc}') from None
    return store, origin


def _references(fielddefs: Any) -> list[str]:
    """Type names a (consts, fields) definition refers to."""
    out = []
    for _name, (node, detail) in fielddefs[1]:
        if node == 2:                      # NAME
            out.append(detail)
        elif node in (3, 4) and detail[0][0] == 2:   # ARRAY / SEQUENCE of a message
            out.append(detail[0][1])
    return out


def msgdef_of(typename: str, store: Any | None = None) -> tuple[str, str]:
    """(concatenated ros2msg definition, RIHS01 hash) of a type, for writing a connection."""
    store = store or writer_typestore()
    text, _ = store.generate_msgdef(typename, ros_version=2)
    return text, store.hash_rihs01(typename)
