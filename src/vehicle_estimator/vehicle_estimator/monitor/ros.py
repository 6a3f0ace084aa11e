"""The thin ROS 2 layer of the monitor: subscribes to the topic contract and feeds a
:class:`~.model.Monitor` with plain dicts. Nothing else here knows about ROS.

Subscriptions are best effort (they match reliable and best-effort publishers alike, and a
slow monitor never holds a publisher back), volatile, keep-last 100. Topic names are the
contract's (``vehicle_estimator.interface``); remap them with ``--ros-args -r from:=to``.
"""
from __future__ import annotations

import array
import threading
import time
from collections.abc import Mapping
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .. import interface as itf
from .model import TOPICS, Monitor

QOS = QoSProfile(depth=100, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.BEST_EFFORT,
                 durability=DurabilityPolicy.VOLATILE)
SKIP_FIELDS = {'covariance', 'orientation_covariance', 'angular_velocity_covariance',
               'linear_acceleration_covariance', 'state_names'}


def message_class(type_name: str) -> type:
    import importlib
    pkg, kind, name = type_name.split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), name)


def to_dict(msg: Any) -> dict[str, Any]:
    """A rosidl message as nested dicts/lists (large covariance arrays left out)."""
    out: dict[str, Any] = {}
    for name in msg.get_fields_and_field_types():
        if name in SKIP_FIELDS:
            continue
        v = getattr(msg, name)
        if hasattr(v, 'get_fields_and_field_types'):
            v = to_dict(v)
        elif isinstance(v, (list, tuple)):
            v = [to_dict(x) if hasattr(x, 'get_fields_and_field_types') else x for x in v]
        elif isinstance(v, array.array) or hasattr(v, 'tolist'):
            v = v.tolist()
        out[name] = v
    return out


class MonitorNode(Node):
    """Subscribes to every topic the monitor reads (``model.TOPICS``) and feeds ``monitor``."""

    def __init__(self, monitor: Monitor, name: str = 'vehicle_monitor', **kwargs: Any) -> None:
        super().__init__(name, **kwargs)
        self.monitor = monitor
        self.subs = []
        for topic in TOPICS:
            cls = message_class(itf.MESSAGE_TYPES[topic])
            self.subs.append(self.create_subscription(cls, topic, self._callback(topic), QOS))

    def _callback(self, topic: str):
        feed = self.monitor.feed

        def callback(msg: Any) -> None:
            feed(topic, to_dict(msg), time.monotonic())
        return callback

    def publisher_counts(self) -> Mapping[str, int]:
        return {s.topic_name: s.get_publisher_count() for s in self.subs}


class RosFeeder:
    """rclpy context + :class:`MonitorNode` spun in a background thread."""

    def __init__(self, monitor: Monitor, args: list[str] | None = None, node_name: str = 'vehicle_monitor') -> None:
        from rclpy.signals import SignalHandlerOptions
        self.context = Context()
        rclpy.init(args=args, context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = MonitorNode(monitor, node_name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._spin, name='ros-monitor', daemon=True)

    def _spin(self) -> None:
        try:
            while not self._stop.is_set() and self.context.ok():
                self.executor.spin_once(timeout_sec=0.1)
        except ExternalShutdownException:
            pass
        except BaseException as exc:  # noqa: BLE001 (reported by the caller)
            self.error = exc

    def start(self) -> RosFeeder:
        self.thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self.thread.is_alive():
            self.thread.join(timeout=5)
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()
