"""Small rclpy helpers shared by the nodes of both packages: parameters, QoS, running a node."""
from __future__ import annotations

import math
import os
import signal
import sys
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


class StartupError(RuntimeError):
    """A node cannot start (bad parameter, missing file): the message says what and why."""


def declare(node: Node, name: str, default: Any, description: str, *, lower: float | None = None,
            upper: float | None = None, choices: Sequence[str] | None = None, read_only: bool = False) -> Any:
    """Declare a parameter with a description (and range) and return its value, validated."""
    desc = ParameterDescriptor(description=description, read_only=read_only)
    if choices:
        desc.additional_constraints = 'one of: ' + ', '.join(choices)
    if (lower is not None or upper is not None) and isinstance(default, (int, float)) and not isinstance(default, bool):
        lo = -math.inf if lower is None else lower
        hi = math.inf if upper is None else upper
        if isinstance(default, int):
            desc.integer_range = [IntegerRange(from_value=int(max(lo, -2**31)), to_value=int(min(hi, 2**31 - 1)), step=0)]
        else:
            desc.floating_point_range = [FloatingPointRange(from_value=float(max(lo, -1.7e308)),
                                                            to_value=float(min(hi, 1.7e308)), step=0.0)]
    try:
        value = node.declare_parameter(name, default, desc).value
    except Exception as exc:  # rclpy raises InvalidParameterValueException, InvalidParameterTypeException
        raise StartupError(f'parameter {name!r}: {exc}') from None
    if choices and value not in choices:
        raise StartupError(f'parameter {name!r} = {value!r}: valid choices are {", ".join(choices)}')
    return value


def check_overrides(node: Node) -> None:
    """Fail on parameters given (params file, -p) that the node does not declare: a typo would
    otherwise be ignored silently."""
    declared = set(node._parameters)                                  # noqa: SLF001 (no public API)
    unknown = sorted(n for n in node._parameter_overrides if n not in declared and not n.startswith('qos_overrides.'))  # noqa: SLF001
    if unknown:
        raise StartupError(f'unknown parameter(s) {", ".join(unknown)} for node {node.get_name()!r}; '
                           f'valid parameters: {", ".join(sorted(declared))}')


def sensor_qos(depth: int, reliable: bool = False) -> QoSProfile:
    """Sensor-data QoS (best effort, volatile, keep last ``depth``), or reliable on request."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(depth),
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)


def reliable_qos(depth: int) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(depth),
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def say(node: Node, text: str, level: str = 'info') -> None:
    """Log through the node while its context is up, else to stderr (at shutdown)."""
    if node.context.ok():
        getattr(node.get_logger(), level)(text)
    else:
        print(f'[{level.upper()}] [{node.get_name()}]: {text}', file=sys.stderr, flush=True)


def fifo_scheduling(priority: int) -> str:
    """Put every thread of this process (the executor's, the middleware's receive and event
    threads) under SCHED_FIFO at ``priority`` (1-99), so that a busy machine cannot delay a
    sample behind other work; threads started later inherit it. ``priority`` 0 leaves the
    scheduling as it is. Returns what the process now runs under, for the log and diagnostics.

    Raises ``PermissionError`` with the remedy where the process may not use real-time
    priorities (it needs CAP_SYS_NICE, or an ``rtprio`` limit of at least ``priority``)."""
    if priority == 0:
        return f'unchanged ({current_scheduling()})'
    param = os.sched_param(priority)
    tids = sorted(int(t) for t in os.listdir('/proc/self/task'))
    for tid in tids:
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, param)
        except ProcessLookupError:          # a thread that has ended since the listing
            continue
        except PermissionError:
            raise PermissionError(
                f'SCHED_FIFO at priority {priority} not permitted: run with CAP_SYS_NICE, or allow it '
                f'with "@group - rtprio {priority}" in /etc/security/limits.conf '
                f'(current RLIMIT_RTPRIO {_rtprio_limit()})') from None
    return f'SCHED_FIFO {priority} ({len(tids)} threads)'


def current_scheduling() -> str:
    """The calling thread's scheduling policy (and real-time priority), e.g. ``SCHED_OTHER``."""
    policy = os.sched_getscheduler(0)
    name = next((n for n in ('SCHED_OTHER', 'SCHED_FIFO', 'SCHED_RR', 'SCHED_BATCH', 'SCHED_IDLE')
                 if getattr(os, n, None) == policy), f'policy {policy}')
    priority = os.sched_getparam(0).sched_priority
    return f'{name} {priority}' if priority else name


def _rtprio_limit() -> str:
    import resource
    soft, hard = resource.getrlimit(resource.RLIMIT_RTPRIO)
    return '/'.join('unlimited' if v == resource.RLIM_INFINITY else str(v) for v in (soft, hard))


#: executors :func:`main_of` can run a node on
EXECUTORS = ('single', 'events')


def make_executor(kind: str):
    """``single``: rclpy's SingleThreadedExecutor; ``events``: rclpy's EventsExecutor (C++,
    ``rclpy.experimental``: no wait set rebuilt in Python per wake-up)."""
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    return SingleThreadedExecutor()


def main_of(make_node: Callable[[], Node], until: Callable[[Node], bool] | None = None,
            args: list[str] | None = None, timeout: Callable[[Node], float] | None = None,
            executor: str = 'single') -> int:
    """Run a node until SIGINT/SIGTERM (or until ``until(node)`` is true), then ``node.close()``
    (while the context is still up, so it can publish a last message) and a clean shutdown.
    ``until`` is evaluated after every executor turn; a turn waits at most ``timeout(node)`` s
    (0.1 s by default) for work. ``executor``: ``single`` (rclpy's SingleThreadedExecutor) or
    ``events`` (rclpy's EventsExecutor).

    Exit status: 0 on a clean end, 2 when the node cannot start (``StartupError``), else the
    node's ``exit_code``. A second signal during the shutdown interrupts it.
    """
    stop = []

    def on_signal(signum, frame):
        if stop:
            raise KeyboardInterrupt
        stop.append(signum)

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    rclpy.init(args=sys.argv if args is None else args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    rc = 0
    if executor not in EXECUTORS:
        raise ValueError(f'executor {executor!r}: valid executors are {", ".join(EXECUTORS)}')
    executor = make_executor(executor)
    try:
        node = make_node()
        executor.add_node(node)
        while not stop and rclpy.ok() and not (until is not None and until(node)):
            executor.spin_once(timeout_sec=0.1 if timeout is None else min(max(timeout(node), 0.0), 0.1))
    except StartupError as exc:
        print(f'error: {exc}', file=sys.stderr, flush=True)
        rc = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        try:
            if node is not None:
                close = getattr(node, 'close', None)
                if close is not None:
                    close()
                executor.remove_node(node)
                node.destroy_node()
        finally:
            executor.shutdown()
            rclpy.try_shutdown()
            for sig, handler in previous.items():
                signal.signal(sig, handler)
    if node is not None:
        rc = getattr(node, 'exit_code', rc) or rc
    return rc
