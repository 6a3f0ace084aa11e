"""Plain-dict messages (``vehicle_estimator.interface``) to rclpy messages and back.

Generic over every rosidl-generated Python message: nested dicts fill nested messages, lists
fill arrays and sequences (of numbers or of nested messages). No rclpy import here; the message
classes come from their packages (``sensor_msgs.msg`` ...), found by type name.
"""
from __future__ import annotations

import importlib
from collections.abc import Mapping
from functools import lru_cache
from typing import Any


@lru_cache(maxsize=None)
def message_class(type_name: str) -> type:
    """The rclpy class of ``pkg/msg/Name`` (also ``pkg/srv/Name``, ``pkg/msg/Name`` as ``pkg.msg.Name``)."""
    parts = type_name.replace('.', '/').split('/')
    if len(parts) != 3:
        raise ValueError(f'message type {type_name!r}: expected package/msg/Name')
    pkg, kind, name = parts
    try:
        module = importlib.import_module(f'{pkg}.{kind}')
        return getattr(module, name)
    except (ImportError, AttributeError):
        raise ValueError(f'message type {type_name!r} is not installed (no {pkg}.{kind}.{name})') from None


def type_name(cls_or_msg: Any) -> str:
    """``sensor_msgs/msg/Imu`` of a message class or instance."""
    cls = cls_or_msg if isinstance(cls_or_msg, type) else type(cls_or_msg)
    module = cls.__module__.split('.')
    return f'{module[0]}/{module[1]}/{cls.__name__}'


@lru_cache(maxsize=None)
def _fields(cls: type) -> dict[str, type | None]:
    """Field name -> element class for fields holding messages (single or sequence), else None."""
    from rosidl_parser.definition import AbstractNestedType, NamespacedType

    out: dict[str, type | None] = {}
    for slot, slot_type in zip(cls.__slots__, cls.SLOT_TYPES):
        name = slot[1:]
        inner = slot_type.value_type if isinstance(slot_type, AbstractNestedType) else slot_type
        if isinstance(inner, NamespacedType):
            out[name] = message_class('/'.join([*inner.namespaces, inner.name]))
        else:
            out[name] = None
    return out


def fill(msg: Any, data: Mapping[str, Any]) -> Any:
    """Set the fields of ``msg`` from ``data`` (keys = field names, recursively); returns ``msg``.
    A message can be filled again (the EKF node reuses its output messages): a sequence of nested
    messages of the same length is filled element by element, in place."""
    fields = _fields(type(msg))
    for key, value in data.items():
        if key not in fields:
            raise KeyError(f'{type_name(msg)} has no field {key!r}; fields: {", ".join(fields)}')
        elem = fields[key]
        if elem is None:
            setattr(msg, key, value)
        elif isinstance(value, dict) or isinstance(value, Mapping):    # dict first: the ABC check is slower
            fill(getattr(msg, key), value)
        elif not isinstance(value, (str, bytes)):
            current = getattr(msg, key)
            if isinstance(current, list) and len(current) == len(value) and all(isinstance(v, Mapping) for v in value):
                for old, v in zip(current, value):      # a message filled again: its elements reused
                    fill(old, v)
            else:
                setattr(msg, key, [fill(elem(), v) if isinstance(v, Mapping) else v for v in value])
        else:
            setattr(msg, key, value)
    return msg


def make(type_or_class: str | type, data: Mapping[str, Any]) -> Any:
    """A new message of a type name or class, filled from ``data``."""
    cls = message_class(type_or_class) if isinstance(type_or_class, str) else type_or_class
    return fill(cls(), data)


def to_dict(msg: Any) -> dict[str, Any]:
    """The inverse of :func:`fill`: nested dicts, lists for arrays and sequences."""
    out: dict[str, Any] = {}
    for name, elem in _fields(type(msg)).items():
        value = getattr(msg, name)
        if elem is not None:
            out[name] = [to_dict(v) for v in value] if isinstance(value, (list, tuple)) else to_dict(value)
        elif isinstance(value, (str, bytes, bool, int, float)):
            out[name] = value
        else:                      # numpy array (fixed arrays), array.array (sequences), list of str
            out[name] = [v.item() if hasattr(v, 'item') else v for v in value]
    return out
