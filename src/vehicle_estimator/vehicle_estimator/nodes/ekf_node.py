"""``ekf_node``: the configured estimator on ROS 2 topics.

Subscribes to the topics of its mapping (the suite's own, ``vehicle_estimator.interface``, or a
mapping file in the replay's format: any message type, scale, offset, SAE signs, wheel speeds in
rad/s, a speed fallback), makes filter steps by the replay's timing rules (``nodes.inputs``,
``bags.stream.LiveTimeline``: steps on one topic at most once per T, the newest sample of each
channel, inputs held with a timeout, a new segment at a backward jump), steps ``Estimator`` and
publishes its outputs stamped with the measurement time. Reports on ``/diagnostics``; services
``~/reset`` (std_srvs/Trigger) and ``~/set_adaptation`` (estimator_msgs/srv/SetAdaptation).
All parameters are declared up front (``nodes.ekf_parameters``, docs/ros_api.md); unknown ones are an error.

Faults (docs/ekf_node.md, "Faults and how the node behaves"): the timing rules (a step waits at most
``sync_timeout`` for a silent topic, duplicates and older messages of a topic dropped and counted,
a backwards jump of more than ``jump_threshold`` resets the filter keeping the learned
parameters; steps at a rate other than 1/T are a WARN); a sensor topic
silent longer than ``topic_timeout`` is a WARN naming it, longer than ``stale_timeout`` an ERROR,
and its elements are NaN meanwhile (predict-only for them); steer or wheel speed missing longer
than ``input_timeout`` holds the estimate (the filter is not stepped) and is a WARN. Learned
parameters start from ``parameters_file`` when it exists and are saved there (atomically) every
``save_period`` s and at shutdown.

    ekf_node --ros-args --params-file config/ekf_node.yaml [-p name:=value]
"""
from __future__ import annotations

import dataclasses
import gc
import math
import threading
import time
from bisect import bisect_left
from collections import deque
from collections.abc import Sequence
from itertools import accumulate

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rcl_interfaces.msg import SetParametersResult
from std_srvs.srv import Trigger

from .. import config as estimator_config
from .. import interface as I
from .. import persistence
from ..errors import ConfigError
from ..estimator import Estimator
from .messages import fill, message_class
from .ros import (StartupError, check_overrides, current_scheduling, declare, fifo_scheduling,
                  main_of, reliable_qos, say, sensor_qos)
from ..bags.errors import BagError
from ..bags.replay import configure
from ..bags.stream import LiveTimeline, block_inputs
from . import inputs as inp
from .ekf_parameters import INPUT_TOPIC_PARAMS, OUTPUT_TOPIC_PARAMS, PARAMETERS

NODE_NAME = 'ekf_node'
#: rclpy's EventsExecutor: less CPU than the SingleThreadedExecutor at 50 Hz (docs/performance.md)
EXECUTOR = 'events'
LEVEL_NAMES = {DiagnosticStatus.OK: 'OK', DiagnosticStatus.WARN: 'WARN', DiagnosticStatus.ERROR: 'ERROR'}
#: latency histogram (arrival of a sample's last message -> its outputs published): bin width, bins
LATENCY_BIN_NS = 10_000
LATENCY_BINS = 5000                 # 0 .. 50 ms; beyond goes into the last bin (the exact maximum is kept)


class LatencyHistogram:
    """Latencies in fixed 10 us bins since start: one list increment per sample, percentiles on demand."""

    def __init__(self, bin_ns: int = LATENCY_BIN_NS, bins: int = LATENCY_BINS) -> None:
        self.bin_ns, self.counts, self.n, self.max_ns = bin_ns, [0] * bins, 0, 0
        self._last = bins - 1

    def add(self, ns: int) -> None:
        if ns < 0:                  # clocks of the transport and of this process disagree: not measurable
            return
        i = ns // self.bin_ns
        self.counts[i if i < self._last else self._last] += 1
        self.n += 1
        if ns > self.max_ns:
            self.max_ns = ns

    def percentiles_ms(self, qs: Sequence[float]) -> list[float]:
        """For each q: the upper edge of the bin holding the q-th percentile (ms; for q = 100 the exact
        maximum), NaN while empty."""
        if not self.n:
            return [math.nan for _ in qs]
        cum = list(accumulate(self.counts))
        out = []
        for q in qs:
            if q >= 100:
                out.append(self.max_ns / 1e6)
                continue
            i = bisect_left(cum, max(int(math.ceil(q / 100 * self.n)), 1))
            # the last bin holds everything beyond: its only known upper bound is the maximum
            out.append((self.max_ns if i >= self._last else min((i + 1) * self.bin_ns, self.max_ns)) / 1e6)
        return out


class EkfNode(Node):
    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self.exit_code = 0
        self._declare_parameters()
        check_overrides(self)
        t_start = time.monotonic()
        self._load_filter()
        ready_s = time.monotonic() - t_start
        self._load_learned_parameters()
        self._wire_inputs()
        self._wire_outputs()
        self._init_counters()
        self._start_timers()
        # everything allocated so far (numba, scipy, the model: ~10^5 objects) moves out of the
        # collector's reach: a full collection then no longer walks them (tens of ms in one sample)
        gc.collect()
        gc.freeze()
        p = self.params
        self.get_logger().info(
            f'{p["config"]}: sensors {", ".join(self.estimator.sensor_names)}; adapting '
            f'{", ".join(self.estimator.system.adapted) or "nothing"}; inputs ({self.mapping.source}, steps on '
            f'{self.mapping.step_on}) {", ".join(self.input_topics)}; outputs {", ".join(self.out_topics.values())}; '
            f'T = {self.T} s; use_sim_time = {self.get_parameter("use_sim_time").value}; '
            f'scheduling {self.scheduling}; Jacobians by {self.estimator.ekf.jacobians}; filter ready in '
            f'{ready_s:.1f} s')

    def _load_filter(self) -> None:
        """The configuration (with the mapping's sensor positions) and the estimator, warmed up."""
        p = self.params
        try:
            config = estimator_config.load(estimator_config.resolve_path(p['config']))
        except (ConfigError, OSError, ValueError) as exc:
            raise StartupError(f'parameter config = {p["config"]!r}: {exc}') from None
        self.mapping, self.known_types = self._mapping(config)
        try:
            self.config = configure(config, self.mapping)      # the mapping's sensor positions
            self.estimator = Estimator(self.config)
            # one throw-away step first: a compiled filter (numba) compiles or loads its kernels
            # on its first call (~0.3 s from the cache; ~30 s on a machine's first start, unless
            # `vehicle-estimator compile` ran), which would otherwise delay the first live sample
            self.get_logger().info('preparing the compiled filter (a first start on this machine compiles '
                                   'it, ~30 s; `vehicle-estimator compile` does that ahead)')
            warm = Estimator(self.config)
            warm.step(np.zeros(len(warm.sensor_names)), 0.0, 15.0)
        except (ConfigError, OSError, ValueError) as exc:
            raise StartupError(f'parameter config = {p["config"]!r}: {exc}') from None
        for caveat in self.config.caveats() + self.config.noise_caveats(self.estimator.noise):
            self.get_logger().warning(caveat)
        self.T = float(self.config.filter.T)
        self.bounds = {a.name: (a.lower, a.upper) for a in self.config.adapted}
        self.gate = self.estimator.ekf.gate_threshold
        self.estimator.set_adaptation(p['adaptation'])

    def _load_learned_parameters(self) -> None:
        """Start from ``parameters_file`` when it exists (values clipped to the bounds)."""
        p = self.params
        self.parameters_file = estimator_config.resolve_path(p['parameters_file']) if p['parameters_file'] else None
        self.start_parameters: dict[str, float] = {}
        self.parameters_saved = 0
        self.save_errors = 0
        self._saver: threading.Thread | None = None
        self._save_lock = threading.Lock()
        self.parameters_source = 'configuration'
        if self.parameters_file is None:
            return
        if not self.parameters_file.exists():
            self.get_logger().info(f'parameters_file {self.parameters_file} does not exist yet: starting from the '
                                   f'configuration, saving there')
            return
        try:
            loaded = persistence.load_parameters(self.parameters_file)
        except (ConfigError, OSError) as exc:
            raise StartupError(f'parameter parameters_file = {p["parameters_file"]!r}: {exc}') from None
        ignored = sorted(set(loaded) - set(self.bounds))
        self.start_parameters = {n: min(max(v, self.bounds[n][0]), self.bounds[n][1])
                                 for n, v in loaded.items() if n in self.bounds}
        clipped = [n for n, v in self.start_parameters.items() if v != loaded[n]]
        self.estimator.reset(u0=None, parameters=self.start_parameters)
        self.parameters_source = str(self.parameters_file)
        self.get_logger().info(
            f'learned parameters from {self.parameters_file}: '
            + ', '.join(f'{n} = {v:.6g}' for n, v in self.start_parameters.items())
            + (f'; not adapted, ignored: {", ".join(ignored)}' if ignored else '')
            + (f'; clipped to their bounds: {", ".join(clipped)}' if clipped else ''))

    def _wire_outputs(self) -> None:
        p = self.params
        out_qos = reliable_qos(p['output_queue_depth'])
        self.out_topics = {v: self.resolve_topic_name(p[f'topics.{k}']) for k, v in OUTPUT_TOPIC_PARAMS.items()
                           if p[f'topics.{k}']}
        self.out_classes = {k: message_class(I.MESSAGE_TYPES[k]) for k in self.out_topics}
        # one message object per output topic, filled again for every sample (publish copies it)
        self.out_messages = {k: cls() for k, cls in self.out_classes.items()}
        self.pubs = {k: self.create_publisher(self.out_classes[k], t, out_qos) for k, t in self.out_topics.items()}
        self.diag_pub = self.create_publisher(DiagnosticArray, p['topics.diagnostics'], reliable_qos(10))
        from estimator_msgs.srv import SetAdaptation
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_service(SetAdaptation, '~/set_adaptation', self._on_set_adaptation)
        self.add_on_set_parameters_callback(self._on_set_parameters)

    def _init_counters(self) -> None:
        self.processed = 0
        self.published = 0
        self.nonfinite = 0
        self.rejected = 0
        self.out_of_range = 0          # beyond the sensors' physical range (skipped by the filter)
        self.stamp_gaps = 0
        self.missed_samples = 0       # inferred from stamp gaps
        self.reset_count = 0
        self.last_reset_reason = ''
        self.last_time_jump = ''
        self.holding = False          # the last step was not estimated (inputs missing)
        self.incomplete = 0           # steps with some sensor missing
        self.segment: int | None = None           # the timeline's segment being estimated
        self.time_jumps = 0
        self.last_rx: dict[str, float] = {}     # topic -> steady receive time of its last message
        self.first_rx: dict[str, float] = {}    # topic -> of its first message
        self.last_stamp: int | None = None
        self.last_publish_stamp: int | None = None
        self.last_estimate = None
        self.step_times: deque[float] = deque(maxlen=500)      # Estimator.step
        self.proc_times: deque[float] = deque(maxlen=500)      # sample released -> outputs published
        # arrival (callback entry, system clock) of the message that completed a sample -> outputs published
        self.latency = LatencyHistogram()
        self._period_start = time.monotonic()
        self._period_processed = 0
        self._period_resets = 0
        self._period_suspect = 0       # samples judged suspect (filters/consistency.py) this period
        self._period_diverged = ''     # the last divergence of this period
        self.last_divergence = ''
        self._period_guard = dataclasses.replace(self.estimator.guard.counters)   # the counts at its start
        self._period_bound_hits = self._bound_hits()
        self._last_processed_wall: float | None = None

    def _start_timers(self) -> None:
        p = self.params
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(min(p['sync_timeout'] / 2, 0.05), self._poll, clock=steady)
        self.create_timer(p['diagnostics_period'], self._publish_diagnostics, clock=steady)
        if self.parameters_file is not None and p['save_period'] > 0:
            self.create_timer(p['save_period'], self._save_in_background, clock=steady)
        try:
            self.scheduling = fifo_scheduling(p['sched_priority'])
        except PermissionError as exc:
            self.scheduling = f'unchanged ({current_scheduling()}): {exc}'
            self.get_logger().warning(f'parameter sched_priority = {p["sched_priority"]}: {exc}')

    # -- inputs -------------------------------------------------------------------------------
    def _mapping(self, config) -> tuple:
        """The mapping (file, or the suite's topics renamed by topics.*) for the configured sensors."""
        p = self.params
        remap = {v: self.resolve_topic_name(p[f'topics.{k}']) for k, v in INPUT_TOPIC_PARAMS.items()}
        kinds = {s.name: s.kind for s in config.sensors.sensors}
        where = f'parameter mapping = {p["mapping"]!r}' if p['mapping'] else 'parameter channels'
        try:
            path = str(estimator_config.resolve_path(p['mapping'])) if p['mapping'] else ''
            bm, types = inp.node_mapping(path, remap, p['channels'], p['jump_threshold'], config.sensors.names, kinds,
                                         config.model.driven_axle, p['free_wheels'])
        except (BagError, ConfigError, OSError, ValueError) as exc:
            hint = '' if p['mapping'] else ' (or give a mapping file: parameter mapping, see config/mapping_example.yaml)'
            raise StartupError(f'{where}: {exc}{hint}') from None
        return bm, {t: (ty or p['channel_type']) for t, ty in types.items()}

    def _wire_inputs(self) -> None:
        """Subscriptions for the mapping's topics, the live timeline over them."""
        p = self.params
        self.input_timeout = p['input_timeout'] if p['input_timeout'] > 0 else self.config.input_timeout
        self.use_header: dict[str, bool] = {}
        self.field_errors: list[str] = []
        self.inputs = inp.topic_inputs(self.mapping, self.known_types)
        self.input_topics = [ti.topic for ti in self.inputs]
        self.sensor_chans = [f'sensor.{n}' for n in self.estimator.sensor_names]
        self.timeline = LiveTimeline(inp.timeline_channels(self.inputs), self.input_topics, self.mapping.step_on,
                                     self.T, self.input_timeout, self.mapping.time_jump, wait=p['sync_timeout'],
                                     max_samples=p['max_pending_samples'], interpolate=self.mapping.interpolate)
        self.in_qos = sensor_qos(p['input_queue_depth'], reliable=p['input_reliability'] == 'reliable')
        self.subscriptions_: dict[str, object] = {}
        self.readers: dict[str, list] = {}
        # Without a mapping file every standard input topic is subscribed, used or not, so that a
        # publisher waiting for its subscribers (sim_node, player) sees this node on all of them.
        unused = [] if p['mapping'] else [t for t in self.known_types if t not in self.input_topics]
        self.unused_messages = {t: 0 for t in unused}
        for t in unused:
            self.subscriptions_[t] = self.create_subscription(message_class(self.known_types[t]), t,
                                                              self._count_unused(t), self.in_qos, raw=True)
        for ti in self.inputs:
            if ti.type:
                self._subscribe(ti, ti.type, at_start=True)
        if len(self.subscriptions_) < len(self.input_topics) + len(unused):
            self.get_logger().info('waiting for the types of ' + ', '.join(
                t for t in self.input_topics if t not in self.subscriptions_) + ' (from their publishers)')
            self._discovery = self.create_timer(0.5, self._discover)

    def _subscribe(self, ti, typename: str, at_start: bool = False) -> None:
        try:
            cls = message_class(typename)
            for name, src in ti.channels.items():
                inp.check_field(cls, src.field)
        except (BagError, ValueError) as exc:
            msg = f'{self.mapping.source}: topic {ti.topic} ({typename}): {exc}'
            if at_start:
                raise StartupError(msg) from None
            self.field_errors.append(msg)
            say(self, msg, 'error')
            return
        header = 'header' in cls.get_fields_and_field_types()
        if ti.stamp == 'header' and not header:         # as the replay says it for a bag
            say(self, f'{ti.topic}: type {typename} has no header; its receive times are used', 'warn')
        self.readers[ti.topic] = [(name, src, inp.field_reader(src.field)) for name, src in ti.channels.items()]
        self.use_header[ti.topic] = header and ti.stamp == 'header'
        self.subscriptions_[ti.topic] = self.create_subscription(cls, ti.topic, self._callback(ti.topic), self.in_qos)

    def _discover(self) -> None:
        """Subscribe to the mapped topics whose type the graph now knows."""
        graph = dict(self.get_topic_names_and_types())
        for ti in self.inputs:
            if ti.topic not in self.subscriptions_ and graph.get(ti.topic) \
                    and not any(ti.topic in e for e in self.field_errors):
                self._subscribe(ti, graph[ti.topic][0])
        if all(t in self.subscriptions_ for t in self.input_topics):
            self._discovery.cancel()

    # -- parameters ---------------------------------------------------------------------------
    def _declare_parameters(self) -> None:
        """Every parameter of ``nodes.ekf_parameters.PARAMETERS``, validated; ``self.params`` by name."""
        p = {prm.name: declare(self, prm.name, prm.default, prm.description, lower=prm.lower, upper=prm.upper,
                               choices=prm.choices, read_only=prm.read_only) for prm in PARAMETERS}
        p['channels'] = [e for e in p['channels'] if e]
        self.params = p

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        for prm in params:
            if prm.name == 'adaptation':
                if prm.type_ != Parameter.Type.BOOL:
                    return SetParametersResult(successful=False, reason='adaptation must be a bool')
                self.estimator.set_adaptation(prm.value)
                self.get_logger().info(f'parameter adaptation {"enabled" if prm.value else "disabled"}')
        return SetParametersResult(successful=True)

    # -- services -----------------------------------------------------------------------------
    def _on_reset(self, request, response):
        self._reset('service request')
        response.success = True
        response.message = 'filter reset to the configured initial state'
        return response

    def _on_set_adaptation(self, request, response):
        result = self.set_parameters([Parameter('adaptation', Parameter.Type.BOOL, bool(request.enable))])[0]
        response.success = bool(result.successful)
        response.message = ('adaptation ' + ('enabled' if request.enable else 'disabled')) if result.successful \
            else result.reason
        return response

    def _reset(self, reason: str) -> None:
        self.estimator.reset()
        self.start_parameters = {}
        self.timeline.restart()
        self.segment = None
        self.last_stamp = None
        self.last_publish_stamp = None
        self._count_reset(reason)
        self.get_logger().warning(f'reset: {reason}')

    def current_parameters(self) -> dict[str, float]:
        est = self.last_estimate
        return dict(est.parameters) if est is not None else dict(self.start_parameters)

    def _on_time_jump(self, old: int, new: int) -> None:
        """A backwards jump of the stamps (a new segment of the timeline): a new filter run,
        learned parameters kept."""
        self.start_parameters = self.current_parameters()
        self.estimator.reset(u0=None, parameters=self.start_parameters)
        self.time_jumps += 1
        self.last_stamp = None
        self.last_publish_stamp = None
        self.last_time_jump = f'{old / 1e9:.3f} -> {new / 1e9:.3f}'
        reason = f'time jump back {(old - new) / 1e9:.3f} s (stamp {self.last_time_jump}), parameters kept'
        self._count_reset(reason)
        self.get_logger().warning(f'reset: {reason}')

    def _save_in_background(self) -> None:
        # the write is fsync'ed: off the executor thread, so that a slow disk never delays samples
        if self._saver is not None and self._saver.is_alive():
            return
        self._saver = threading.Thread(target=self.save_parameters, name='save_parameters', daemon=True)
        self._saver.start()

    def save_parameters(self) -> bool:
        """The learned parameters to ``parameters_file`` (atomically); False if there is nothing to save or it failed."""
        est = self.last_estimate
        if self.parameters_file is None or est is None:
            return False
        try:
            with self._save_lock:
                persistence.save_parameters(self.parameters_file, dict(est.parameters), dict(est.parameter_std))
        except OSError as exc:
            self.save_errors += 1
            say(self, f'learned parameters not saved to {self.parameters_file}: {exc}', 'error')
            return False
        self.parameters_saved += 1
        return True

    def _bound_hits(self) -> int:
        gate = self.estimator.gate
        return 0 if gate is None else int(gate.bound_hits.sum())

    def _count_reset(self, reason: str) -> None:
        self.reset_count += 1
        self.last_reset_reason = reason
        self._period_resets += 1

    # -- samples ------------------------------------------------------------------------------
    def _callback(self, topic: str):
        """The subscription callback of ``topic``. The EventsExecutor of this rclpy cannot hand
        over the message info (SystemError), so the latency starts at the callback's entry."""
        def on_message(msg) -> None:
            self._on_message(topic, msg, time.time_ns())
        return on_message

    def _count_unused(self, topic: str):
        def on_unused(raw) -> None:           # raw CDR bytes: nothing decoded, only counted
            self.unused_messages[topic] += 1
        return on_unused

    def _on_message(self, topic: str, msg, received_ns: int | None = None) -> None:
        if self.use_header[topic]:
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        else:                                      # the receive time, as a recorder's log time
            stamp = self.get_clock().now().nanoseconds
        stamp -= self.mapping.latency_ns(topic)    # time.latency: measured that much earlier
        values = {}
        for name, src, read in self.readers[topic]:
            values[name] = inp.convert(src, read(msg))
        now = time.monotonic()
        self.last_rx[topic] = now
        self.first_rx.setdefault(topic, now)
        self._run(self.timeline.add(topic, stamp, values, now), received_ns)

    def _poll(self) -> None:
        self._run(self.timeline.poll(time.monotonic()))

    def _run(self, blocks, received_ns: int | None = None) -> None:
        """Step the filter over released steps (the replay's ``block_inputs``), one sample at a time."""
        for blk in blocks:
            if blk.segment != self.segment:
                if self.segment is not None:
                    self._on_time_jump(self.last_stamp or 0, int(blk.stamps[0]))
                self.segment = blk.segment
            Y, steer, w, w_free = block_inputs(blk, self.sensor_chans)
            for k in range(len(blk.stamps)):
                self._process(int(blk.stamps[k]), Y[k], float(steer[k]), float(w[k]),
                              received_ns if k == len(blk.stamps) - 1 else None, float(w_free[k]))
        self.holding = self.timeline.last_step is not None and self.timeline.last_step != self.last_stamp

    def _process(self, stamp: int, y: np.ndarray, steer: float, w: float, received_ns: int | None = None,
                 w_free: float = math.nan) -> None:
        t_in = time.perf_counter()
        if self.last_stamp is not None:
            gap = (stamp - self.last_stamp) / 1e9
            if gap > 1.5 * self.T:
                self.stamp_gaps += 1
                self.missed_samples += max(int(round(gap / self.T)) - 1, 0)
        self.last_stamp = stamp
        self.incomplete += int(not np.isfinite(y).all())
        t0 = time.perf_counter()
        range0 = self.estimator.ekf.counters.measurements_out_of_range
        est = self.estimator.step(y, steer, w, w_free=w_free)
        self.step_times.append(time.perf_counter() - t0)
        self.out_of_range += max(self.estimator.ekf.counters.measurements_out_of_range - range0, 0)
        self.processed += 1
        self._period_processed += 1
        self._last_processed_wall = time.monotonic()
        self.nonfinite += int(np.count_nonzero(~np.isfinite(y)))
        self.rejected += int(np.count_nonzero(est.rejected))
        if est.event:
            self._count_reset(est.event)
            self.get_logger().warning(f'filter event at stamp {stamp}: {est.event}')
        if est.consistency == 'suspect':
            self._period_suspect += 1
        elif est.consistency == 'diverged':
            self._period_diverged = self.last_divergence = est.event or 'diverged'
            self.get_logger().error(f'filter diverged at stamp {stamp}: {est.event}')
        self.last_estimate = est
        rate = self.params['publish_rate']
        if rate > 0 and self.last_publish_stamp is not None and \
                stamp - self.last_publish_stamp < 1e9 / rate - 0.5 * self.T * 1e9:
            return
        self.last_publish_stamp = stamp
        frame = self.params['frame_id']
        out = I.estimate_messages(est, stamp, self.bounds, self.gate)
        if I.TOPIC_TWIST in self.pubs:
            out[I.TOPIC_TWIST] = I.twist_message(est, stamp)
        for key, data in out.items():
            if key in self.pubs:
                data['header']['frame_id'] = frame
                self.pubs[key].publish(fill(self.out_messages[key], data))
        self.published += 1
        self.proc_times.append(time.perf_counter() - t_in)
        if received_ns:                              # released by the arrival of its last message
            self.latency.add(time.time_ns() - received_ns)

    # -- diagnostics --------------------------------------------------------------------------
    def silence(self, now: float) -> dict[str, float]:
        """Seconds (steady) since each input topic's last message; a topic never heard of counts from
        the first message of any topic."""
        first = min(self.first_rx.values()) if self.first_rx else now
        return {t: now - self.last_rx.get(t, first) for t in self.input_topics}

    def health(self, now: float) -> tuple[int, str, list[str]]:
        """(level, message, silent topics) at steady time ``now``; the message lists every problem, worst first."""
        p = self.params
        silence = self.silence(now)
        silent = [t for t, dt in silence.items() if dt > p['topic_timeout']]
        if self.processed == 0 and not self.timeline.stats().skipped and not self.field_errors:
            heard = bool(self.last_rx)
            return (DiagnosticStatus.WARN, 'waiting for inputs' if not heard else
                    'inputs arriving, no sample processed yet (steer / wheel speed missing?)', silent)
        errors, warnings = [], []
        if self._last_processed_wall is not None and now - self._last_processed_wall > p['stale_timeout']:
            errors.append(f'stale: no sample processed for {now - self._last_processed_wall:.1f} s')
        stale = [t for t, dt in silence.items() if dt > p['stale_timeout']]
        if stale:
            errors.append('stale: ' + ', '.join(f'{t} silent {silence[t]:.1f} s' if t in self.last_rx
                                                 else f'{t} never heard' for t in stale))
        est = self.last_estimate
        if est is not None and not (all(map(math.isfinite, est.states.values()))
                                    and all(map(math.isfinite, est.parameters.values()))):
            errors.append('non-finite estimate')
        if self._period_diverged:
            errors.append(self._period_diverged)
        errors += self.field_errors
        period = self.timeline.step_period()
        if abs(period - self.T) > 0.1 * self.T:
            warnings.append(f'steps every {period * 1e3:.1f} ms on {self.timeline.step_topic}, but the filter period '
                            f'T is {self.T * 1e3:.1f} ms: set filter.T to its period or step on a topic at least as '
                            f'fast as 1/T (mapping time.step_on)')
        if self._period_suspect:
            why = self.estimator.monitor.why or 'suspect earlier in the period'
            warnings.append(f'suspect: {why} ({self._period_suspect} samples this period)')
        g, g0 = self.estimator.guard.counters, self._period_guard
        for n, what in ((g.steer_rejected - g0.steer_rejected, 'steer beyond its limit'),
                        (g.w_rejected - g0.w_rejected, 'wheel-speed jumps'),
                        (g.w_free_rejected - g0.w_free_rejected, 'free-axle wheel speeds beyond the speed limit'),
                        (g.readings_frozen - g0.readings_frozen, 'frozen readings')):
            if n > 0:
                warnings.append(f'inputs rejected: {n} {what} this period')
        gate = self.estimator.gate
        if gate is not None and self._bound_hits() > self._period_bound_hits:
            warnings.append(f'adaptation: {next(e for e in reversed(gate.events) if "bound" in e)}')
        if self.holding:
            warnings.append('estimate held: steer / wheel speed missing')
        if self._period_resets and not self._period_diverged:
            warnings.append(f'filter reset: {self.last_reset_reason}')
        late = [t for t in silent if t not in stale]
        if late:
            warnings.append(f'no data on {", ".join(late)}')
        if errors:
            return DiagnosticStatus.ERROR, '; '.join(errors + warnings), silent
        if warnings:
            return DiagnosticStatus.WARN, '; '.join(warnings), silent
        return DiagnosticStatus.OK, 'running', silent

    def diagnostics(self) -> DiagnosticArray:
        """The ``ekf_node: filter`` status of the period since the last call (which starts the next)."""
        now = time.monotonic()
        level, message, silent = self.health(now)
        rate = self._period_processed / max(now - self._period_start, 1e-9)
        self._period_start, self._period_processed, self._period_resets = now, 0, 0
        self._period_suspect, self._period_diverged = 0, ''
        self._period_guard = dataclasses.replace(self.estimator.guard.counters)
        self._period_bound_hits = self._bound_hits()
        values = {'update_rate_hz': f'{rate:.2f}', **self._count_values(), **self._state_values(now, silent),
                  **self._timing_values(), **self._named_values()}
        status = DiagnosticStatus(level=level, name=f'{self.get_name()}: filter', message=message,
                                  hardware_id='vehicle_estimator',
                                  values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
        arr = DiagnosticArray(status=[status])
        arr.header.stamp = self.get_clock().now().to_msg()
        return arr

    def _count_values(self) -> dict:
        """Samples, messages, measurements, resets and rejected inputs, counted since the start."""
        tl, live = self.timeline, self.timeline.live
        order, st = tl.order_stats, tl.stats()
        est = self.last_estimate
        return {
            'samples_processed': self.processed,
            'samples_published': self.published,
            'samples_dropped': st.skipped,
            'samples_incomplete': self.incomplete,
            'samples_held_no_input': st.skipped,
            'samples_wheels_disagree': st.wheels_disagree,
            'samples_missed_stamp_gaps': self.missed_samples,
            'step_topic': tl.step_topic,
            'step_period_ms': f'{tl.step_period() * 1e3:.2f}',
            'messages_received': live.messages,
            'messages_decimated': st.decimated,
            'messages_late_dropped': live.late,
            'messages_duplicate': sum(o.duplicates for o in order.values()),
            'messages_out_of_order': sum(o.out_of_order for o in order.values()),
            'sync_timeouts': live.steps_waited_out,
            'sync_overflows': live.overflow,
            'sync_pending': tl.pending_messages,
            'measurements_rejected': self.rejected,
            'measurements_nonfinite': self.nonfinite,
            'measurements_out_of_range': self.out_of_range,
            'resets': self.reset_count,
            'last_reset_reason': self.last_reset_reason,
            'consistency': est.consistency if est is not None else '',
            'samples_suspect': self.estimator.monitor.counts['suspect'],
            'divergences': self.estimator.monitor.recoveries,
            'last_divergence': self.last_divergence,
            'inputs_steer_rejected': self.estimator.guard.counters.steer_rejected,
            'inputs_wheel_speed_rejected': self.estimator.guard.counters.w_rejected,
            'readings_frozen': self.estimator.guard.counters.readings_frozen,
            'time_jumps': self.time_jumps,
            'last_time_jump': self.last_time_jump,
        }

    def _state_values(self, now: float, silent: list[str]) -> dict:
        return {
            'estimate_held': self.holding,
            'sensor_timeouts': ', '.join(silent),
            'sensors_stale': ', '.join(t for t, dt in self.silence(now).items() if dt > self.params['stale_timeout']),
            'parameters_file': '' if self.parameters_file is None else str(self.parameters_file),
            'parameters_source': self.parameters_source,
            'parameters_saved': self.parameters_saved,
            'parameters_save_errors': self.save_errors,
            'adapting': self.estimator.adapting,
            'last_stamp': '' if self.last_stamp is None else f'{self.last_stamp / 1e9:.3f}',
        }

    def _timing_values(self) -> dict:
        steps = np.array(self.step_times) * 1e3 if self.step_times else np.array([math.nan])
        procs = np.array(self.proc_times) * 1e3 if self.proc_times else np.array([math.nan])
        values = {
            'step_time_ms_mean': f'{float(np.mean(steps)):.3f}',
            'step_time_ms_max': f'{float(np.max(steps)):.3f}',
            'processing_ms_mean': f'{float(np.mean(procs)):.3f}',
            'processing_ms_max': f'{float(np.max(procs)):.3f}',
            'latency_samples': self.latency.n,
            'latency_from': 'callback entry',
            'scheduling': self.scheduling,
            'jacobians': self.estimator.ekf.jacobians,
        }
        for q, v in zip(('p50', 'p90', 'p99', 'max'), self.latency.percentiles_ms((50, 90, 99, 100))):
            values[f'latency_ms_{q}'] = f'{v:.3f}'
        return values

    def _named_values(self) -> dict:
        """Per input topic, per adapted parameter."""
        tl, live, est, values = self.timeline, self.timeline.live, self.last_estimate, {}
        for t in self.input_topics:
            values[f'messages {t}'] = tl.topics[t].read
            if live.waited_for.get(t):
                values[f'steps without {t}'] = live.waited_for[t]
        for t, n in self.unused_messages.items():
            values[f'messages {t} (not used)'] = n
        if est is not None:
            for n, v in est.parameters.items():
                values[f'parameter {n}'] = f'{v:.6g} +- {est.parameter_std[n]:.3g}'
        gate = self.estimator.gate
        if gate is not None:
            for i, n in enumerate(gate.names):
                values[f'adaptation {n}'] = ('held after reaching a bound' if gate.held[i] else
                                             'adapting' if gate.walking[i] else 'walk held: no information')
                values[f'bound hits {n}'] = int(gate.bound_hits[i])
        return values

    def _publish_diagnostics(self) -> None:
        self.diag_pub.publish(self.diagnostics())

    def close(self) -> None:
        try:
            self._run(self.timeline.finish())
            self._publish_diagnostics()
        except Exception as exc:   # context already shut down: nothing to publish into  # noqa: BLE001
            say(self, f'final outputs not published: {exc}', 'warning')
        if self.save_parameters():
            say(self, f'learned parameters saved to {self.parameters_file}')
        say(self, f'stopped: {self.processed} samples processed, {self.published} published')


def main(args: list[str] | None = None) -> int:
    return main_of(EkfNode, args=args, executor=EXECUTOR)


if __name__ == '__main__':
    raise SystemExit(main())
