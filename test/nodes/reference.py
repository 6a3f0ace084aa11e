"""The in-process reference of the node tests: one sample's message dicts (all of one stamp, as
the simulator publishes them) -> ``Estimator.step``'s arguments, read through the contract's
channels; what the node's timeline gives for such a synchronised stream."""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from vehicle_estimator.interface import Channel, front_wheel_speed, get_field


def sample_inputs(messages: Mapping[str, Any], sensors: Sequence[Channel], steer: Channel,
                  wheel_front_left: Channel, wheel_front_right: Channel) -> tuple[np.ndarray, float, float]:
    """``(measurements, steer, w)``: NaN where a message is missing; ``w`` the mean of the finite
    front wheel speeds."""
    def value(ch: Channel) -> float:
        msg = messages.get(ch.topic)
        return math.nan if msg is None else float(get_field(msg, ch.field))
    y = np.array([value(ch) for ch in sensors], dtype=float)
    return y, value(steer), front_wheel_speed(value(wheel_front_left), value(wheel_front_right))
