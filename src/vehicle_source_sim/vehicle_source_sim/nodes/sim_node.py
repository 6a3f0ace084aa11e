"""``sim_node``: a scenario of the source simulator, published live on the input topics.

The whole run is simulated at start-up (``vehicle_source_sim.simulate``, much faster than real
time); then sample k goes out at ``start + k T`` (T = 1/rate): in real time on a wall-clock
timer, or ``speedup`` times faster with ``/clock`` for ``use_sim_time`` consumers. Each sample is
``/clock`` (if published) and then the five input topics (sensor-data QoS) and the ground truth
(reliable), all stamped with the simulated time ``start + k T``; the messages are those of
``vehicle_estimator.interface.sim_sample_messages`` (the bag tools write the same). A run with
perturbed parameters also publishes their true values on ``/vehicle/true_parameters``.
Publishing starts once the subscribers have matched (``min_subscribers`` on every input topic,
``min_ground_truth_subscribers`` on the ground truth) or ``match_timeout`` has passed; the node
exits at the end of the scenario (``exit_at_end``) or on SIGINT/SIGTERM.

    sim_node --ros-args --params-file config/sim_node.yaml [-p scenario:=step_steer]
"""
from __future__ import annotations

import argparse
import math
import time

from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg

from vehicle_estimator import interface as I
from vehicle_estimator.nodes.messages import fill, message_class
from vehicle_estimator.nodes.ros import StartupError, check_overrides, declare, main_of, reliable_qos, say, sensor_qos

from ..cli import _perturb_arg
from ..params import ConfigError, default_config_path, load_config
from ..scenarios import list_scenarios
from ..sim import SimulationError, simulate

NODE_NAME = 'sim_node'
OUTPUT_TOPICS = I.INPUT_TOPICS + (I.TOPIC_GROUND_TRUTH,)


class SimNode(Node):
    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self.exit_code = 0
        duration, rate, source_config, perturb, input_depth = self._declare_parameters()
        check_overrides(self)
        self._simulate(duration, rate, source_config, perturb)
        self._create_publishers(input_depth)
        self.state = 'waiting'
        self.k = 0
        self.done = False
        self._t_wait = time.monotonic()
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._wait_timer = self.create_timer(0.02, self._check_matched, clock=self._steady)
        self._timer = None

    def _declare_parameters(self) -> tuple:
        """Every parameter; the settings the node keeps as attributes, the rest returned."""
        d = lambda *a, **k: declare(self, *a, **k)  # noqa: E731
        ro = {'read_only': True}
        self.scenario = d('scenario', 'cog_identification', 'scenario of the source simulator',
                          choices=tuple(list_scenarios()), **ro)
        self.seed = d('seed', 101, 'random seed of the scenario inputs and sensor noise', lower=0, **ro)
        duration = d('duration', 0.0, 's; 0: the scenario length', lower=0.0, upper=1e6, **ro)
        rate = d('rate', 50.0, 'Hz: sample rate (T = 1/rate, a whole multiple of the 1 ms integration step)',
                 lower=1.0, upper=1000.0, **ro)
        self.real_time = d('real_time', True, 'true: publish in real time; false: speedup x faster', **ro)
        self.speedup = d('speedup', 5.0, 'real-time factor when real_time is false', lower=0.01, upper=1000.0, **ro)
        self.publish_clock = d('publish_clock', False, 'publish /clock (simulated time) for use_sim_time consumers',
                               **ro)
        self.start_time = d('start_time', -1.0, 's since the epoch of the first stamp; < 0: the wall-clock time '
                            'at which publishing starts', **ro)
        source_config = d('source_config', '', 'source-vehicle YAML; empty: config/source_vehicle.yaml of the '
                          'source tree (or the built-in defaults)', **ro)
        perturb = d('perturb', '', 'parameters that drift, NAME=LAMBDA,... (lambda: relative drift per minute, '
                                   'e.g. h=0.2,b=0.2); empty: none', **ro)
        self.frame_id = d('frame_id', I.BASE_FRAME, 'frame_id of every message', **ro)
        self.wait = d('wait_for_subscribers', True, 'wait for subscribers before publishing the first sample', **ro)
        self.min_subs = d('min_subscribers', 1, 'subscribers each input topic needs before starting', lower=0, **ro)
        self.min_truth_subs = d('min_ground_truth_subscribers', 0, 'subscribers the ground truth (and the true '
                                'parameters of a perturbed run) need before starting', lower=0, **ro)
        self.match_timeout = d('match_timeout', 30.0, 's to wait for subscribers, then start anyway; 0: forever',
                               lower=0.0, **ro)
        self.exit_at_end = d('exit_at_end', True, 'exit after the last sample (else stay up until SIGINT/SIGTERM)',
                             **ro)
        self.end_timeout = d('end_timeout', 5.0, 's to wait at the end until the reliable ground truth is '
                             'acknowledged', lower=0.0, **ro)
        input_depth = d('input_queue_depth', 50, 'QoS depth of the input publishers', lower=1, **ro)
        self.reliable_inputs = d('reliable_inputs', False, 'inputs with reliable QoS instead of sensor data '
                                 '(best effort)', **ro)
        return duration, rate, source_config, perturb, input_depth

    def _simulate(self, duration: float, rate: float, source_config: str, perturb: str) -> None:
        """The whole run, simulated before the first sample is published."""
        try:
            self.T = 1.0 / rate
            cfg = source_config or default_config_path()
            kw = {}
            if cfg:
                params, layout, noise = load_config(cfg)
                kw = {'params': params, 'sensors': layout, 'noise': noise}
            t0 = time.process_time()
            self.sim = simulate(self.scenario, seed=self.seed, duration=duration or None, T=self.T,
                                perturb=_perturb_arg(perturb), **kw)
        except (ConfigError, SimulationError, ValueError, OSError, argparse.ArgumentTypeError) as exc:
            raise StartupError(str(exc)) from None
        self.noise_var = {k: v * v for k, v in self.sim.noise.std().items()}
        self.N = self.sim.N
        self.true_parameters = {k: float(v.mean()) for k, v in self.sim.eta_true.items()}
        self.get_logger().info(
            f'{self.scenario} (seed {self.seed}): {self.N} samples at {rate:g} Hz ({self.sim.t[-1]:.2f} s) simulated '
            f'in {time.process_time() - t0:.2f} s CPU; config {cfg or "built-in defaults"}; true h = '
            f'{self.true_parameters["h"]:.4g} m, b = {self.true_parameters["b"]:.4g} m; '
            f'{"real time" if self.real_time else f"{self.speedup:g}x real time"}'
            f'{", /clock" if self.publish_clock else ""}')

    def _create_publishers(self, input_depth: int) -> None:
        in_qos = reliable_qos(input_depth) if self.reliable_inputs else sensor_qos(input_depth)
        self.classes = {t: message_class(I.MESSAGE_TYPES[t]) for t in OUTPUT_TOPICS}
        self.pubs = {t: self.create_publisher(self.classes[t], t, in_qos) for t in I.INPUT_TOPICS}
        self.pubs[I.TOPIC_GROUND_TRUTH] = self.create_publisher(self.classes[I.TOPIC_GROUND_TRUTH],
                                                                I.TOPIC_GROUND_TRUTH, reliable_qos(100))
        # a perturbed run also publishes its true parameter time series (as the bag writer does)
        self.true_names = I.sim_true_parameter_names(self.sim)
        if self.true_names:
            self.classes[I.TOPIC_TRUE_PARAMETERS] = message_class(I.MESSAGE_TYPES[I.TOPIC_TRUE_PARAMETERS])
            self.pubs[I.TOPIC_TRUE_PARAMETERS] = self.create_publisher(
                self.classes[I.TOPIC_TRUE_PARAMETERS], I.TOPIC_TRUE_PARAMETERS, reliable_qos(100))
        self.clock_pub = None
        if self.publish_clock:
            self.clock_pub = self.create_publisher(
                ClockMsg, '/clock', QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                                               reliability=ReliabilityPolicy.RELIABLE,
                                               durability=DurabilityPolicy.VOLATILE))

    # -- start --------------------------------------------------------------------------------
    def _matched(self) -> bool:
        truth = [t for t in (I.TOPIC_GROUND_TRUTH, I.TOPIC_TRUE_PARAMETERS) if t in self.pubs]
        return (all(self.pubs[t].get_subscription_count() >= self.min_subs for t in I.INPUT_TOPICS)
                and all(self.pubs[t].get_subscription_count() >= self.min_truth_subs for t in truth))

    def _check_matched(self) -> None:
        if self.state != 'waiting':
            return
        waited = time.monotonic() - self._t_wait
        if self.wait and not self._matched():
            if not (self.match_timeout > 0 and waited > self.match_timeout):
                return
            counts = {t: p.get_subscription_count() for t, p in self.pubs.items()}
            self.get_logger().warning(f'starting without all subscribers after {waited:.1f} s: {counts}')
        self._wait_timer.cancel()
        self.state = 'running'
        self.t_start = time.monotonic()
        self.stamp0 = time.time_ns() if self.start_time < 0 else int(round(self.start_time * 1e9))
        self.factor = 1.0 if self.real_time else self.speedup
        period = max(self.T / self.factor, 0.002)
        self._timer = self.create_timer(period, self._tick, clock=self._steady)
        self.get_logger().info(f'publishing {self.N} samples from stamp {self.stamp0 / 1e9:.3f} s '
                               f'(subscribers matched after {waited:.2f} s)')
        self._tick()

    # -- publishing ---------------------------------------------------------------------------
    def stamp_of(self, k: int) -> int:
        return self.stamp0 + int(round(k * self.T * 1e9))

    def _tick(self) -> None:
        if self.state != 'running':
            return
        due = min(int(math.floor((time.monotonic() - self.t_start) * self.factor / self.T + 1e-6)) + 1, self.N)
        while self.k < due:
            self._publish(self.k)
            self.k += 1
        if self.k >= self.N:
            self._timer.cancel()
            self.state = 'finished'
            self.get_logger().info(f'finished: {self.N} samples in {time.monotonic() - self.t_start:.2f} s')
            self._finish()

    def _publish(self, k: int) -> None:
        stamp = self.stamp_of(k)
        if self.clock_pub is not None:
            clock = ClockMsg()
            clock.clock.sec, clock.clock.nanosec = divmod(stamp, 1_000_000_000)
            self.clock_pub.publish(clock)
        messages = I.sim_sample_messages(self.sim, k, stamp, self.noise_var)
        if self.true_names:
            messages[I.TOPIC_TRUE_PARAMETERS] = I.true_parameters_message(
                stamp, {n: self.sim.eta_true[n][k] for n in self.true_names})
        for topic, data in messages.items():
            if 'header' in data:
                data['header']['frame_id'] = self.frame_id
            self.pubs[topic].publish(fill(self.classes[topic](), data))

    def _finish(self) -> None:
        if self.end_timeout > 0:
            for topic, pub in self.pubs.items():
                if not pub.wait_for_all_acked(Duration(seconds=self.end_timeout)):
                    self.get_logger().warning(f'{topic}: not every sample acknowledged within {self.end_timeout} s')
        if self.exit_at_end:
            self.done = True

    def close(self) -> None:
        if self.state == 'running':
            say(self, f'stopped at sample {self.k} of {self.N}')


def main(args: list[str] | None = None) -> int:
    return main_of(SimNode, until=lambda node: node.done, args=args)


if __name__ == '__main__':
    raise SystemExit(main())
