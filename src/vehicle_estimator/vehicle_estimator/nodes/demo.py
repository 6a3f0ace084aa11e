"""``demo`` (``make demo``): the source simulator and the EKF node live on loopback.

1. reserves a free ROS_DOMAIN_ID (loopback-only discovery);
2. starts ``ekf_node`` (config/ekf_node.yaml) as a process and waits until this process's
   subscriptions have matched its outputs;
3. starts ``sim_node`` (config/sim_node.yaml: cog_identification, 50 Hz, real time; for 60 s, a
   minute in which h and b settle), which waits for the EKF node and this process on every
   input topic;
4. records every topic of the contract into ``bags/demo_<YYYYmmdd_HHMMSS>/`` (rosbag2, MCAP) and
   prints the adapted parameters with 2-sigma as they converge;
5. stops the EKF node with SIGTERM and prints a summary: final parameters with 2-sigma against
   the simulator's true values and whether they settled (1-sigma at most 15 % of the value, the
   truth within 2-sigma), RMS state errors against the ground truth, samples processed, latency
   and CPU.
Node logs go to ``<bag>/logs/``.
"""
from __future__ import annotations

import argparse
import math
import signal
import sys
import time
from pathlib import Path

import numpy as np

from .. import interface as I
from . import launch

STATE_FIELDS = ('u', 'v', 'p', 'r', 'roll', 'sideslip')
UNITS = {'u': 'm/s', 'v': 'm/s', 'p': 'rad/s', 'r': 'rad/s', 'roll': 'rad', 'sideslip': 'rad'}


#: s: the demo's run, long enough for the adapted parameters of config/estimator.yaml to settle
DURATION = 60.0
#: a parameter has settled when its 1-sigma is at most this share of its value and the truth
#: lies within 2-sigma
SETTLED_RSD = 0.15


def repo_root() -> Path:
    for parent in Path(__file__).resolve().parents:
        if (parent / 'config' / 'ekf_node.yaml').is_file():
            return parent
    return Path.cwd()


def true_parameters(source_config: str | None, ekf_params: Path) -> dict[str, float]:
    """Observer-equivalent parameters of the source vehicle (unperturbed scenarios), h from the
    roll-axis height h0 of the estimator configuration that ``ekf_params`` names."""
    import yaml
    from vehicle_source_sim import SourceParams, default_config_path, load_config

    from .. import config as C
    cfg = source_config or default_config_path()
    params = load_config(cfg)[0] if cfg else SourceParams()
    node = launch.node_parameters(yaml.safe_load(ekf_params.read_text()), 'ekf_node')
    estimator = C.load(C.resolve_path(node.get('config', 'config/estimator.yaml')))
    return params.observer_equivalent(h0=float(estimator.eta[C.PARAM_NAMES.index('h0')]))


class Monitor:
    """Collects what the demo needs from the recorded messages (decoded from their CDR bytes)."""

    def __init__(self, live: bool) -> None:
        from rclpy.serialization import deserialize_message

        from .messages import message_class
        self.deserialize = deserialize_message
        self.cls = {t: message_class(I.MESSAGE_TYPES[t]) for t in
                    (I.TOPIC_STATE, I.TOPIC_GROUND_TRUTH, I.TOPIC_PARAMETERS, I.TOPIC_DIAGNOSTICS)}
        self.truth: dict[int, tuple[float, ...]] = {}
        self.state: dict[int, tuple[float, ...]] = {}
        self.latency: list[float] = []
        self.parameters = None
        self.first_stamp: int | None = None
        self.diag: dict[str, str] = {}
        self.health_reports: list[tuple[float, str]] = []    # (receive time, 'LEVEL: message')
        self.last_truth = 0.0                                # receive time of the last ground truth
        self.running = False
        self.live = live

    def __call__(self, topic: str, data: bytes, receive_ns: int) -> None:
        cls = self.cls.get(topic)
        if cls is None:
            return
        msg = self.deserialize(data, cls)
        if topic == I.TOPIC_DIAGNOSTICS:
            for st in msg.status:
                if st.name.endswith(': filter'):
                    before = int(self.diag.get('samples_processed', 0))
                    self.diag = {kv.key: kv.value for kv in st.values}
                    level = st.level[0] if isinstance(st.level, bytes) else int(st.level)
                    if self.running and int(self.diag.get('samples_processed', 0)) > before:
                        key = f'{("OK", "WARN", "ERROR", "STALE")[min(level, 3)]}: {st.message}'
                        self.health_reports.append((time.monotonic(), key))
            return
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if self.first_stamp is None:
            self.first_stamp = stamp
        if topic == I.TOPIC_PARAMETERS:
            self.parameters = (stamp, [(p.name, p.value, p.std) for p in msg.parameters])
        elif topic == I.TOPIC_STATE:
            self.state[stamp] = tuple(getattr(msg, f) for f in STATE_FIELDS)
            if self.live:
                self.latency.append((time.time_ns() - stamp) / 1e6)
        elif topic == I.TOPIC_GROUND_TRUTH:
            self.truth[stamp] = tuple(getattr(msg, f) for f in STATE_FIELDS)
            self.last_truth = time.monotonic()

    def health(self) -> dict[str, int]:
        """Health reports while the scenario ran (after its end the inputs go silent, then stale)."""
        out: dict[str, int] = {}
        for t, key in self.health_reports:
            if t <= self.last_truth + 0.25:
                out[key] = out.get(key, 0) + 1
        return out

    def line(self, truth: dict[str, float]) -> str:
        if self.parameters is None:
            return ''
        stamp, params = self.parameters
        t = (stamp - self.first_stamp) / 1e9
        parts = [f'{n} = {v:7.3f} +- {2 * s:5.3f} (true {truth.get(n, math.nan):.3f})' for n, v, s in params]
        return f't = {t:5.2f} s  ' + '   '.join(parts) + f'   [{len(self.state)} samples]'

    def rms(self) -> dict[str, float]:
        common = sorted(set(self.state) & set(self.truth))
        if not common:
            return {}
        e = np.array([self.state[s] for s in common]) - np.array([self.truth[s] for s in common])
        return dict(zip(STATE_FIELDS, np.sqrt(np.mean(e ** 2, axis=0))))


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='demo', description=__doc__.split('\n\n')[0])
    ap.add_argument('--scenario', default=None, help='scenario of sim_node (default: from config/sim_node.yaml)')
    ap.add_argument('--seed', type=int, default=None, help='seed (default: from config/sim_node.yaml)')
    ap.add_argument('--duration', type=float, default=DURATION, help=f's (default: {DURATION:g})')
    ap.add_argument('--fast', type=float, default=0.0, metavar='SPEEDUP',
                    help='run SPEEDUP x faster than real time with /clock (use_sim_time) instead of live')
    ap.add_argument('--bags', type=Path, default=None, help='folder for the bag (default: bags/ of the repository)')
    ap.add_argument('--domain-id', type=int, default=None, help='ROS_DOMAIN_ID (default: a free one)')
    ap.add_argument('--ekf-params', type=Path, default=None, help='params file of ekf_node (config/ekf_node.yaml)')
    ap.add_argument('--sim-params', type=Path, default=None, help='params file of sim_node (config/sim_node.yaml)')
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    demo = _Demo(args)
    try:
        demo.start_ekf()
        demo.start_sim()
        demo.watch()
        return demo.finish()
    except KeyboardInterrupt:
        print('\n==> interrupted', flush=True)
        return 130
    except RuntimeError as exc:
        print(f'\n==> demo failed: {exc}', flush=True)
        return 1
    finally:
        demo.close()


class _Demo:
    """One demo run: ekf_node and sim_node as processes, this process recording and watching."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.args, self.root = args, repo_root()
        self.ekf_params = args.ekf_params or self.root / 'config' / 'ekf_node.yaml'
        self.sim_params = args.sim_params or self.root / 'config' / 'sim_node.yaml'
        if args.domain_id is None:
            # from the top of the range: the tests take the lowest free ids, people pick small ones
            self.domain, self.lock = launch.allocate_domain_id(range(launch.DOMAIN_IDS.stop - 1, 0, -1))
        else:
            self.domain, self.lock = args.domain_id, None
        import os
        os.environ['ROS_DOMAIN_ID'] = str(self.domain)
        launch.force_loopback(os.environ)
        self.env = launch.ros_environment(self.domain)
        self.bag = (args.bags or self.root / 'bags') / time.strftime('demo_%Y%m%d_%H%M%S')
        self.stop: list[int] = []
        signal.signal(signal.SIGINT, self._on_signal)
        signal.signal(signal.SIGTERM, self._on_signal)

        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        from .recorder import BagRecorder

        print(f'==> demo on loopback, ROS_DOMAIN_ID={self.domain} (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST)',
              flush=True)
        rclpy.init(args=[], domain_id=self.domain, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('demo')
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.live = args.fast <= 0
        self.monitor = Monitor(self.live)
        self.recorder = BagRecorder(self.node, self.bag, dict(I.MESSAGE_TYPES), listener=self.monitor)
        self.logs = self.bag / 'logs'
        self.logs.mkdir(parents=True, exist_ok=True)
        self.procs: dict[str, launch.NodeProcess] = {}
        self.truth = true_parameters(None, self.ekf_params)

    def _on_signal(self, signum, frame) -> None:
        if self.stop:
            raise KeyboardInterrupt
        self.stop.append(signum)

    def _shown(self, path: Path) -> Path:
        return path.relative_to(self.root) if path.is_relative_to(self.root) else path

    def spin_until(self, cond, timeout: float, what: str) -> bool:
        deadline = time.monotonic() + timeout
        while not cond():
            if self.stop:
                raise KeyboardInterrupt
            for name, p in self.procs.items():
                if p.poll() is not None and p.poll() != 0:
                    raise RuntimeError(f'{name} exited with status {p.poll()} while {what}; log: {p.log_path}\n'
                                       + p.output()[-2000:])
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.05)
        return True

    def start_ekf(self) -> None:
        ekf_args = ['--params-file', str(self.ekf_params)] + (['-p', 'use_sim_time:=true'] if not self.live else [])
        print(f'==> starting ekf_node ({self._shown(self.ekf_params)})', flush=True)
        self.procs['ekf_node'] = launch.NodeProcess('ekf_node', self.env, ekf_args, log=self.logs / 'ekf_node.log',
                                                    cwd=self.root)
        outputs = [I.TOPIC_STATE, I.TOPIC_PARAMETERS, I.TOPIC_TYRE_LOADS, I.TOPIC_INNOVATIONS]
        if not self.spin_until(lambda: self.recorder.matched(outputs), 60.0, 'starting'):
            raise RuntimeError('ekf_node outputs not matched within 60 s')

    def start_sim(self) -> None:
        args = self.args
        sim_args = ['--params-file', str(self.sim_params), '-p', 'min_subscribers:=2',
                    '-p', 'min_ground_truth_subscribers:=1']
        for key, value in (('scenario', args.scenario), ('seed', args.seed), ('duration', args.duration)):
            if value is not None:
                sim_args += ['-p', f'{key}:={value}']
        if not self.live:
            sim_args += ['-p', 'real_time:=false', '-p', f'speedup:={args.fast}', '-p', 'publish_clock:=true']
        print('==> starting sim_node (' + ' '.join(a for a in sim_args[2:] if a != '-p') + ')', flush=True)
        self.procs['sim_node'] = launch.NodeProcess('sim_node', self.env, sim_args, log=self.logs / 'sim_node.log',
                                                    cwd=self.root)
        print(f'==> recording into {self._shown(self.bag)}; sim_node simulates the scenario, then publishes '
              f'{"live" if self.live else f"{args.fast:g}x faster"}', flush=True)

    def watch(self) -> None:
        """Until sim_node ends: the running line; the wall time and ekf_node's CPU at the first estimate."""
        monitor, tty = self.monitor, sys.stdout.isatty()
        monitor.running = True
        t_start = time.monotonic()
        last_print = 0.0
        self.run_start: list[tuple[float, float | None]] = []

        def sim_done():
            nonlocal last_print
            now = time.monotonic()
            if not self.run_start and monitor.state:
                self.run_start.append((now, self.procs['ekf_node'].cpu_seconds()))
            if now - last_print >= (0.25 if tty else 1.0):
                last_print = now
                text = monitor.line(self.truth)
                if text:
                    print(('\r' + text + '\033[K') if tty else '  ' + text, end='' if tty else '\n', flush=True)
            return self.procs['sim_node'].poll() is not None
        self.spin_until(sim_done, 3600.0, 'running')
        if tty:
            print(flush=True)
        self.wall = time.monotonic() - t_start
        monitor.running = False

    def finish(self) -> int:
        """Every ground-truth sample estimated, then ekf_node stopped and the summary printed."""
        procs, monitor, rc = self.procs, self.monitor, 0
        if procs['sim_node'].poll() != 0:
            raise RuntimeError(f'sim_node exited with status {procs["sim_node"].poll()}:\n'
                               + procs['sim_node'].output()[-2000:])
        self.spin_until(lambda: len(monitor.state) >= len(monitor.truth), 10.0, 'finishing')
        self.spin_until(lambda: int(monitor.diag.get('samples_processed', -1)) >= len(monitor.state), 5.0, 'finishing')
        cpu = procs['ekf_node'].cpu_seconds()
        start = self.run_start
        if start and cpu is not None and start[0][1] is not None:      # CPU share while samples flowed
            span = max(monitor.last_truth - start[0][0], 1e-9)
            cpu = (cpu, cpu - start[0][1] if monitor.last_truth > start[0][0] else None, span)
        else:
            cpu = (cpu, None, None)
        ekf_rc = procs['ekf_node'].stop(signal.SIGTERM)
        if ekf_rc != 0:
            rc = 1
            print(f'ekf_node exited with status {ekf_rc}; log: {procs["ekf_node"].log_path}')
        self.recorder.close()
        summary(monitor, self.truth, procs, self.wall, cpu, self.recorder, self.root, self.live)
        return rc

    def close(self) -> None:
        import rclpy
        for p in self.procs.values():
            p.stop(signal.SIGTERM)
        self.recorder.close()
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown()
        if self.lock is not None:
            self.lock.close()


def summary(monitor: Monitor, truth: dict[str, float], procs, wall: float, cpu: tuple, recorder,
            root: Path, live: bool) -> None:
    print('==> summary')
    d = monitor.diag
    print(f'  samples: {len(monitor.truth)} published by sim_node, {d.get("samples_processed", "?")} processed by '
          f'ekf_node ({d.get("samples_dropped", "?")} dropped, {d.get("samples_incomplete", "?")} incomplete), '
          f'{len(monitor.state)} estimates received')
    health = monitor.health()
    if health:
        print('  filter health during the run (/diagnostics): '
              + ', '.join(f'{k} ({n}x)' for k, n in sorted(health.items())))
    if monitor.parameters is not None:
        print(f'  {"parameter":10s} {"estimate":>10s} {"2-sigma":>9s} {"true":>8s} {"error/sigma":>12s} '
              f'{"1-sigma/value":>14s}  settled')
        for n, v, s in monitor.parameters[1]:
            tv = truth.get(n, math.nan)
            rsd = s / abs(v) if v else math.inf
            settled = rsd <= SETTLED_RSD and abs(v - tv) <= 2 * s
            print(f'  {n:10s} {v:10.4f} {2 * s:9.4f} {tv:8.4f} {(v - tv) / s if s > 0 else math.nan:12.2f} '
                  f'{100 * rsd:13.1f}%  {"yes" if settled else "no"}')
    rms = monitor.rms()
    if rms:
        print('  RMS error vs ground truth: ' + ', '.join(f'{k} {v:.4g} {UNITS[k]}' for k, v in rms.items())
              + f' ({len(set(monitor.state) & set(monitor.truth))} samples)')
    if live and monitor.latency:
        lat = np.array(monitor.latency)
        print(f'  latency measurement stamp -> estimate here: median {np.median(lat):.1f} ms, '
              f'95 % {np.percentile(lat, 95):.1f} ms, max {lat.max():.1f} ms')
    total, during, span = cpu
    if total is not None:
        share = f'{during:.2f} s while samples flowed ({100 * during / span:.0f} % of one core), ' \
            if during is not None else ''
        print(f'  ekf_node CPU: {share}{total:.2f} s with start-up; per sample: EKF step '
              f'{d.get("step_time_ms_mean", "?")} ms, sample in -> outputs published {d.get("processing_ms_mean", "?")} '
              f'ms (means of the last 500)')
    path = recorder.path
    size = sum(f.stat().st_size for f in path.glob('*.mcap')) if path.exists() else 0
    shown = path.relative_to(root) if path.is_relative_to(root) else path
    print(f'  bag: {shown} ({sum(recorder.counts.values())} messages, {size / 1e6:.1f} MB; logs in {shown}/logs)')


if __name__ == '__main__':
    raise SystemExit(main())
