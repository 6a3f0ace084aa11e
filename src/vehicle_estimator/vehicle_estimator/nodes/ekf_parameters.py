"""The parameters of ``ekf_node`` (ROS-free): declared by the node from this table, written into
docs/ros_api.md by ``vehicle-estimator ros-api`` (a test keeps the page current) and checked
against config/ekf_node.yaml and the launch files."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from .. import interface as I

#: parameter name (under ``topics.``) -> the contract's topic; the defaults are these names
#: relative to the node's namespace (``__ns:=/car1``: /car1/vehicle/accel/front, ...)
INPUT_TOPIC_PARAMS = {'accel_front': I.TOPIC_ACCEL_FRONT, 'accel_rear': I.TOPIC_ACCEL_REAR, 'gyro': I.TOPIC_GYRO,
                      'steer': I.TOPIC_STEER, 'wheel_speeds': I.TOPIC_WHEEL_SPEEDS}
OUTPUT_TOPIC_PARAMS = {'state': I.TOPIC_STATE, 'parameters': I.TOPIC_PARAMETERS, 'tyre_loads': I.TOPIC_TYRE_LOADS,
                       'innovations': I.TOPIC_INNOVATIONS, 'twist': I.TOPIC_TWIST}


@dataclass(frozen=True)
class Parameter:
    name: str
    default: Any
    description: str
    lower: float | None = None
    upper: float | None = None
    choices: tuple[str, ...] | None = None
    read_only: bool = True            # read at start-up only


def _topics() -> list[Parameter]:
    out = [Parameter(f'topics.{k}', v.lstrip('/'), f'input topic ({I.MESSAGE_TYPES[v]}) without a mapping file; '
                     f'relative: in the node\'s namespace') for k, v in INPUT_TOPIC_PARAMS.items()]
    out += [Parameter(f'topics.{k}', v.lstrip('/'), f'output topic ({I.MESSAGE_TYPES[v]}); relative: in the node\'s '
                      f'namespace' + ("; '': not published" if k == 'twist' else '')) for k, v in OUTPUT_TOPIC_PARAMS.items()]
    return out + [Parameter('topics.diagnostics', I.TOPIC_DIAGNOSTICS, 'diagnostics topic')]


PARAMETERS: tuple[Parameter, ...] = (
    Parameter('config', 'config/estimator.yaml', 'estimator configuration YAML (model, sensors, adapted parameters, '
              'noise file, T); a relative path is looked up in the working directory, the source tree, then the '
              'installed share folder'),
    Parameter('adaptation', True, 'parameter adaptation on/off (also ~/set_adaptation)', read_only=False),
    Parameter('mapping', '', "mapping file (the replay's format, config/mapping_example.yaml): the topic, field, "
              'scale, offset and sign convention of every sensor and input, and the timing (time.step_on, '
              "time.time_jump); '': the suite's own topics (topics.*, channels)"),
    *_topics(),
    Parameter('channels', [''], 'without a mapping file: extra or replacement sensor channels NAME=TOPIC:FIELD for '
              "sensors of the configuration without a standard topic; '' entries are ignored"),
    Parameter('channel_type', 'sensor_msgs/msg/Imu', 'message type of the topics added by channels'),
    Parameter('free_wheels', False, "without a mapping file: the other axle's wheels of topics.wheel_speeds as "
              "w_free, their slip under the brakes measured, not inferred from brake_share_rear (a mapping file's "
              'inputs.w_free)'),
    Parameter('sync_timeout', 0.1, 's (receive time): a step waits this long for a topic without a message at or '
              'after it, then goes without it (NaN for its sensors, inputs held)', lower=0.001, upper=10.0),
    Parameter('topic_timeout', 0.5, 's (receive time): a topic silent this long is reported (WARN)',
              lower=0.001, upper=60.0),
    Parameter('stale_timeout', 2.0, 's (receive time): a topic silent this long, or no sample processed this long '
              'after the first one, is an ERROR', lower=0.01, upper=600.0),
    Parameter('jump_threshold', 1.0, "s (measurement time): a topic's stamp this far before its last one is a "
              'backwards time jump (looped bag, restarted simulator): the filter is reset, keeping the learned '
              'parameters (with a mapping file: its time.time_jump)', lower=0.001, upper=3600.0),
    Parameter('input_timeout', 0.0, 's (measurement time): steer / wheel speed held this long over gaps, then the '
              'estimate is held; 0: input_timeout of the configuration', lower=0.0, upper=60.0),
    Parameter('max_pending_samples', 500, 'samples a topic keeps while no step uses them (a silent step topic); '
              'then the older half is forgotten and counted', lower=10, upper=100000),
    Parameter('parameters_file', '', 'learned-parameter file (YAML, persistence format): loaded at start if it '
              "exists, saved atomically every save_period and at shutdown; '': none"),
    Parameter('save_period', 60.0, 's (steady clock) between saves of the learned parameters; 0: only at shutdown',
              lower=0.0, upper=86400.0),
    Parameter('input_reliability', 'best_effort', 'QoS reliability of the input subscriptions (best_effort: sensor '
              'data, matches any publisher)', choices=('best_effort', 'reliable')),
    Parameter('input_queue_depth', 200, 'QoS depth of each input subscription', lower=1, upper=100000),
    Parameter('output_queue_depth', 200, 'QoS depth of the output publishers (reliable)', lower=1, upper=100000),
    Parameter('publish_rate', 0.0, 'Hz (measurement time): output decimation; 0: every sample',
              lower=0.0, upper=10000.0),
    Parameter('diagnostics_period', 1.0, 's (steady clock) between /diagnostics messages', lower=0.01, upper=3600.0),
    Parameter('frame_id', I.BASE_FRAME, 'frame_id of the outputs'),
    Parameter('sched_priority', 0, "real-time priority (SCHED_FIFO, 1-99) of all the node's threads, so that other "
              'work on the machine cannot delay a sample; 0: the default scheduling. Needs CAP_SYS_NICE or an rtprio '
              'limit', lower=0, upper=99),
)


def markdown() -> str:
    """docs/ros_api.md: the node's topics, services and parameters, from the tables above."""
    out = ['# ekf_node: ROS API', '',
           'Generated by `vehicle-estimator ros-api` from `nodes/ekf_parameters.py` and `interface.py` (do not',
           'edit; `test/nodes/test_ros_api.py` checks it is current). What each output holds, the timing rules,',
           'diagnostics and faults: [ekf_node.md](ekf_node.md).', '', '## Topics', '',
           '| parameter | default (relative: in the node\'s namespace) | type | direction |', '|---|---|---|---|']
    for k, v in INPUT_TOPIC_PARAMS.items():
        out.append(f'| `topics.{k}` | `{v.lstrip("/")}` | `{I.MESSAGE_TYPES[v]}` | in (without a mapping file) |')
    for k, v in OUTPUT_TOPIC_PARAMS.items():
        out.append(f'| `topics.{k}` | `{v.lstrip("/")}` | `{I.MESSAGE_TYPES[v]}` | out |')
    out.append(f'| `topics.diagnostics` | `{I.TOPIC_DIAGNOSTICS}` | `{I.MESSAGE_TYPES[I.TOPIC_DIAGNOSTICS]}` | out |')
    out += ['', 'With `mapping:=FILE` the inputs are the topics the file names (any installed type).', '',
            '## Services', '', '| service | type |', '|---|---|',
            '| `~/reset` | `std_srvs/srv/Trigger` |', '| `~/set_adaptation` | `estimator_msgs/srv/SetAdaptation` |', '',
            '## Parameters', '', '| name | default | range | at run time | description |', '|---|---|---|---|---|']
    for prm in PARAMETERS:
        rng = ('one of ' + ', '.join(prm.choices) if prm.choices else
               '' if prm.lower is None and prm.upper is None else f'{prm.lower} .. {prm.upper}')
        default = repr(prm.default) if isinstance(prm.default, (list, str)) else str(prm.default).lower() \
            if isinstance(prm.default, bool) else str(prm.default)
        out.append(f'| `{prm.name}` | `{default}` | {rng} | {"no" if prm.read_only else "yes"} | '
                   f'{prm.description.replace("|", "/")} |')
    return '\n'.join(out) + '\n'
