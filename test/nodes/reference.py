"""The in-process reference of the node tests: one sample's message dicts (all of one stamp, as
the simulator publishes them) -> ``Estimator.step``'s arguments, read through the contract's
channels; what the node's timeline gives for such a synchronised stream."""
from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pytest

from vehicle_estimator.interface import Channel, axle_wheel_speed, get_field


def sample_inputs(messages: Mapping[str, Any], sensors: Sequence[Channel], steer: Channel,
                  wheel_front_left: Channel, wheel_front_right: Channel) -> tuple[np.ndarray, float, float]:
    """``(measurements, steer, w)``: NaN where a message is missing; ``w`` the mean of the finite
    front wheel speeds."""
    def value(ch: Channel) -> float:
        msg = messages.get(ch.topic)
        return math.nan if msg is None else float(get_field(msg, ch.field))
    y = np.array([value(ch) for ch in sensors], dtype=float)
    return y, value(steer), axle_wheel_speed(value(wheel_front_left), value(wheel_front_right))


def spin_until(executor, cond, what: str, procs=(), timeout: float = 60.0, state=lambda: '') -> None:
    """Spin ``executor`` until ``cond()``; fail with the processes' logs (and ``state()``) when a
    process exits badly or ``timeout`` s pass."""
    deadline = time.monotonic() + timeout
    while not cond():
        for p in procs:
            if p.poll() not in (None, 0):
                pytest.fail(f'{p.name} exited with {p.poll()} while {what}:\n{p.output()[-3000:]}')
        if time.monotonic() > deadline:
            logs = '\n'.join(f'--- {p.name}:\n{p.output()[-2500:]}' for p in procs)
            pytest.fail(f'timed out after {timeout} s: {what}\n{state()}\n{logs}')
        executor.spin_once(timeout_sec=0.02)


def observed(obs) -> str:
    """What an observer node of the tests has received (its ``received`` and ``diagnostics``)."""
    last = obs.diagnostics[-1].values if obs.diagnostics else {}
    return f'received { {t: len(v) for t, v in obs.received.items()} }\nlast diagnostics {last}'
