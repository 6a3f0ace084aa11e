"""ekf_node live at 50 Hz on loopback: latency, CPU, memory and sample accounting of one run.

    .venv/bin/python benchmarks/node_bench.py [--duration 60] [--runs 3] [--json out.json]
        [--sample-every 10] [--profile ekf.prof] [--ekf-arg name:=value ...]

Starts ``ekf_node`` (``config/ekf_node.yaml``, default settings: best-effort inputs) and then
``sim_node`` (the ``cog_identification`` scenario stretched to ``--duration`` s, real time,
wall-clock stamps, default sensor-data QoS) as their own processes in a free ROS domain
(``nodes.launch.allocate_domain_id``) with loopback-only discovery, and this process as a
subscriber of ``/estimator/state`` and ``/diagnostics``. Reported per run:

* **latency in the node**: from the DDS reception of the message that completed a sample to the
  publication of the sample's last output (``time.time_ns()`` against the message info's
  ``received_timestamp``, both the system clock), from the histogram ``ekf_node`` keeps (10 us
  bins, ``latency_ms_p50`` ... on ``/diagnostics``): p50, p90, p99, max over every sample of the run;
* **end to end**: from a sample's stamp (the simulator's wall clock when it was due) to the DDS
  reception of its ``/estimator/state`` here: p50, p99, max (includes the simulator's timer
  lateness and one more hop);
* **CPU** of ``ekf_node`` (``/proc/<pid>/stat`` utime + stime) from its first estimate to its last,
  as a share of one core, and of ``sim_node``;
* **memory**: ``ekf_node`` RSS every ``--sample-every`` s;
* **accounting**: samples published by the simulator, processed, counted as dropped or missed
  (stamp gaps), incomplete; the largest ``sync_pending``; the lag of the last estimate behind the
  last sample.

With ``--runs N`` the runs follow each other and the medians are printed at the end. ``--json``
writes every run's numbers (and the RSS series) for scripts and the slow soak test
(``test/nodes/test_soak.py``). ``--profile FILE`` runs ``ekf_node`` under cProfile (slower).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import signal
import statistics
import sys
import tempfile
import time
from pathlib import Path

from machine import describe  # benchmarks/machine.py (run as a script from any folder)

from vehicle_estimator import interface as I
from vehicle_estimator.nodes import launch
from vehicle_estimator.nodes.launch import NodeProcess

ROOT = Path(__file__).resolve().parents[1]
EKF_PARAMS = ROOT / 'config' / 'ekf_node.yaml'
SIM_PARAMS = ROOT / 'config' / 'sim_node.yaml'
T = 0.02


def rss_mb(pid: int) -> float:
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return math.nan


def percentiles(values, qs=(50, 90, 99)):
    if not values:
        return {f'p{q}': math.nan for q in qs} | {'max': math.nan}
    s = sorted(values)
    out = {f'p{q}': s[min(max(int(math.ceil(q / 100 * len(s))) - 1, 0), len(s) - 1)] for q in qs}
    out['max'] = s[-1]
    return out


class Observer:
    """This process's node: receive stamps of /estimator/state, the last /diagnostics of ekf_node."""

    def __init__(self, context):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        from vehicle_estimator.nodes.messages import message_class
        from vehicle_estimator.nodes.ros import reliable_qos

        self.node = Node('node_bench', context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.e2e_ns: list[int] = []          # stamp -> reception here, per estimate
        self.first_wall: float | None = None
        self.last_wall: float | None = None
        self.first_stamp: int | None = None
        self.last_stamp: int | None = None
        self.count = 0
        self.diag: dict[str, str] = {}
        self.diag_level = 0
        self.diag_count = 0
        self.reports: list[tuple[int, str]] = []      # distinct (level, message)

        def on_state(msg, info):
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            self.e2e_ns.append(info['received_timestamp'] - stamp)
            self.last_stamp = stamp
            if self.first_stamp is None:
                self.first_stamp = stamp
            self.count += 1
            self.last_wall = time.monotonic()
            if self.first_wall is None:
                self.first_wall = self.last_wall

        def on_diag(msg):
            for st in msg.status:
                if st.name == 'ekf_node: filter':
                    self.diag = {kv.key: kv.value for kv in st.values}
                    self.diag_level = ord(st.level) if isinstance(st.level, bytes) else int(st.level)
                    self.diag_count += 1
                    if not self.reports or self.reports[-1] != (self.diag_level, st.message):
                        self.reports.append((self.diag_level, st.message))

        self.state_sub = self.node.create_subscription(message_class(I.MESSAGE_TYPES[I.TOPIC_STATE]),
                                                       I.TOPIC_STATE, on_state, reliable_qos(200))
        self.node.create_subscription(DiagnosticArray, I.TOPIC_DIAGNOSTICS, on_diag, reliable_qos(10))

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            self.executor.spin_once(timeout_sec=min(left, 0.05))

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()


def wait(cond, what: str, timeout: float, obs: Observer, procs=()) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        for p in procs:
            if p.poll() not in (None, 0):
                raise RuntimeError(f'{p.name} exited with {p.poll()} while {what}:\n{p.output()[-3000:]}')
        if time.monotonic() > deadline:
            raise RuntimeError(f'timed out after {timeout} s: {what}\n'
                               + '\n'.join(f'--- {p.name}:\n{p.output()[-2000:]}' for p in procs))
        obs.executor.spin_once(timeout_sec=0.05)


def run_once(duration: float, context, env, logs: Path, *, sample_every: float = 10.0, profile: str | None = None,
             ekf_args=(), scenario: str = 'cog_identification', seed: int = 101, progress=None) -> dict:
    """One run (see the module docstring); returns its numbers."""
    ros_args = ['--params-file', str(EKF_PARAMS)]
    for a in ekf_args:
        ros_args += ['-p', a]
    if profile:
        ekf = NodeProcess('cProfile', env, ros_args, args=['-o', str(profile), '-m', launch.MODULES['ekf_node']],
                          log=logs / 'ekf_node.log', cwd=ROOT)
        ekf.name = 'ekf_node'
    else:
        ekf = NodeProcess('ekf_node', env, ros_args, log=logs / 'ekf_node.log', cwd=ROOT)
    obs = Observer(context)
    sim = None
    try:
        wait(lambda: obs.state_sub.get_publisher_count() > 0, 'waiting for ekf_node', 120, obs, [ekf])
        sim = NodeProcess('sim_node', env, ['--params-file', str(SIM_PARAMS), '-p', f'scenario:={scenario}',
                                            '-p', f'seed:={seed}', '-p', f'duration:={float(duration)}'],
                          log=logs / 'sim_node.log', cwd=ROOT)
        pattern = re.compile(r'publishing (\d+) samples from stamp ([0-9.]+) s')
        wait(lambda: pattern.search(sim.output() or ''), 'waiting for sim_node to start publishing',
             120 + duration / 30, obs, [ekf, sim])
        n_samples = int(pattern.search(sim.output()).group(1))
        wait(lambda: obs.count > 0, 'waiting for the first estimate', 30, obs, [ekf, sim])
        cpu0, sim_cpu0, wall0 = ekf.cpu_seconds(), sim.cpu_seconds(), time.monotonic()
        series = [{'t': 0.0, 'rss_mb': rss_mb(ekf.pid), 'cpu_s': 0.0, 'estimates': obs.count}]
        pending_max = 0
        next_sample = wall0 + sample_every
        cpu_last = (wall0, cpu0, sim_cpu0, obs.count)
        e2e_from = 0
        while sim.poll() is None:
            obs.spin_for(0.2)
            pending_max = max(pending_max, int(obs.diag.get('sync_pending', 0)))
            now = time.monotonic()
            if obs.last_wall is not None and obs.count > cpu_last[3]:
                cpu_last = (obs.last_wall, ekf.cpu_seconds(), sim.cpu_seconds(), obs.count)
            if now >= next_sample:
                next_sample += sample_every
                interval = percentiles([x / 1e6 for x in obs.e2e_ns[e2e_from:]], (50, 99))
                e2e_from = len(obs.e2e_ns)
                series.append({'t': round(now - wall0, 2), 'rss_mb': round(rss_mb(ekf.pid), 2),
                               'cpu_s': round(ekf.cpu_seconds() - cpu0, 3), 'estimates': obs.count,
                               'sync_pending': int(obs.diag.get('sync_pending', 0)),
                               'e2e_ms_p50': round(interval['p50'], 3), 'e2e_ms_p99': round(interval['p99'], 3)})
                if progress:
                    progress(series[-1])
        if sim.poll() != 0:
            raise RuntimeError(f'sim_node exited with {sim.poll()}:\n{sim.output()[-3000:]}')
        obs.spin_for(1.0)                                        # the last estimates
        if obs.count > cpu_last[3]:
            cpu_last = (obs.last_wall, ekf.cpu_seconds(), sim.cpu_seconds(), obs.count)
        n_diag = obs.diag_count
        wait(lambda: obs.diag_count > n_diag, 'waiting for the last diagnostics', 10, obs, [ekf])
        d = dict(obs.diag)
        series.append({'t': round(time.monotonic() - wall0, 2), 'rss_mb': round(rss_mb(ekf.pid), 2),
                       'cpu_s': round(ekf.cpu_seconds() - cpu0, 3), 'estimates': obs.count})
        span = max(cpu_last[0] - wall0, 1e-9)
        m = pattern.search(sim.output())
        stamp0 = int(round(float(m.group(2)) * 1e3)) * 1_000_000          # logged to the ms
        # samples lost before the first and after the last estimate (stamps are stamp0 + k T)
        leading = int(round((obs.first_stamp - stamp0) / (T * 1e9)))
        trailing = n_samples - 1 - int(round((obs.last_stamp - stamp0) / (T * 1e9)))
        e2e = percentiles([x / 1e6 for x in obs.e2e_ns])
        result = {
            'duration_s': duration, 'samples_published': n_samples, 'estimates_received': obs.count,
            'samples_processed': int(d['samples_processed']), 'samples_dropped': int(d['samples_dropped']),
            'samples_missed_stamp_gaps': int(d['samples_missed_stamp_gaps']),
            'samples_incomplete': int(d['samples_incomplete']), 'sync_timeouts': int(d['sync_timeouts']),
            'sync_overflows': int(d['sync_overflows']), 'sync_pending_max': pending_max,
            'samples_held_no_input': int(d['samples_held_no_input']), 'resets': int(d['resets']),
            'samples_lost_before_first_estimate': leading, 'samples_lost_after_last_estimate': trailing,
            'latency_ms': {q: float(d[f'latency_ms_{q}']) for q in ('p50', 'p90', 'p99', 'max')},
            'latency_samples': int(d['latency_samples']),
            'processing_ms_mean': float(d['processing_ms_mean']), 'step_time_ms_mean': float(d['step_time_ms_mean']),
            'e2e_ms': {k: round(v, 3) for k, v in e2e.items()},
            'ekf_cpu_percent': round(100 * (cpu_last[1] - cpu0) / span, 2),
            'sim_cpu_percent': round(100 * (cpu_last[2] - sim_cpu0) / span, 2),
            'cpu_window_s': round(span, 2),
            'rss_mb': series,
            'diagnostics_reports': obs.reports,
            'loadavg': os.getloadavg(),
        }
        result['ekf_exit'] = ekf.stop(signal.SIGTERM)
        if 'Traceback' in ekf.output():
            raise RuntimeError(f'ekf_node raised:\n{ekf.output()[-3000:]}')
        return result
    finally:
        ekf.stop(signal.SIGTERM)
        if sim is not None:
            sim.stop(signal.SIGTERM)
        obs.close()


def summary_line(r: dict) -> str:
    lat, e2e = r['latency_ms'], r['e2e_ms']
    rss = r['rss_mb']
    return (f"latency in ekf_node p50 {lat['p50']:.2f} p90 {lat['p90']:.2f} p99 {lat['p99']:.2f} max {lat['max']:.2f} ms "
            f"({r['latency_samples']} samples); stamp -> estimate here p50 {e2e['p50']:.2f} p99 {e2e['p99']:.2f} "
            f"max {e2e['max']:.2f} ms; ekf_node CPU {r['ekf_cpu_percent']:.1f} % of one core "
            f"(sim_node {r['sim_cpu_percent']:.1f} %) over {r['cpu_window_s']:.0f} s; "
            f"samples {r['samples_published']} published, {r['samples_processed']} processed, "
            f"{r['samples_dropped']} dropped, {r['samples_missed_stamp_gaps']} missed, "
            f"{r['samples_incomplete']} incomplete; RSS {rss[0]['rss_mb']:.1f} -> {rss[-1]['rss_mb']:.1f} MB; "
            f"load {r['loadavg'][0]:.2f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--duration', type=float, default=60.0, help='s of samples at 50 Hz per run (default 60)')
    ap.add_argument('--runs', type=int, default=1)
    ap.add_argument('--sample-every', type=float, default=10.0, help='s between RSS / CPU samples (default 10)')
    ap.add_argument('--json', type=Path, help='write the runs as JSON here')
    ap.add_argument('--profile', type=Path, help='run ekf_node under cProfile, stats to this file')
    ap.add_argument('--ekf-arg', action='append', default=[], help='extra ekf_node parameter name:=value')
    ap.add_argument('--logs', type=Path, help='folder for the node logs (default: a temporary one)')
    ap.add_argument('--quiet', action='store_true', help='no progress lines')
    args = ap.parse_args(argv)

    import rclpy
    from rclpy.context import Context

    domain, lock = launch.allocate_domain_id()
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    launch.force_loopback(os.environ)
    env = launch.ros_environment(domain)
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    logs = args.logs or Path(tempfile.mkdtemp(prefix='node_bench_'))
    logs.mkdir(parents=True, exist_ok=True)
    print(f'machine: {describe()}; load average {os.getloadavg()[0]:.2f}; ROS domain {domain}; logs {logs}', flush=True)
    progress = None if args.quiet else (lambda s: print(f'    {s}', flush=True))
    runs = []
    try:
        for i in range(args.runs):
            run_logs = logs / f'run{i + 1}'
            run_logs.mkdir(exist_ok=True)
            r = run_once(args.duration, context, env, run_logs, sample_every=args.sample_every,
                         profile=str(args.profile) if args.profile else None, ekf_args=args.ekf_arg, progress=progress)
            runs.append(r)
            print(f'run {i + 1}: {summary_line(r)}', flush=True)
    finally:
        context.try_shutdown()
        lock.close()
    if len(runs) > 1:
        med = lambda f: statistics.median(f(r) for r in runs)  # noqa: E731
        print(f"median of {len(runs)} runs: latency in ekf_node p50 {med(lambda r: r['latency_ms']['p50']):.2f} "
              f"p99 {med(lambda r: r['latency_ms']['p99']):.2f} max {med(lambda r: r['latency_ms']['max']):.2f} ms; "
              f"stamp -> estimate p50 {med(lambda r: r['e2e_ms']['p50']):.2f} p99 {med(lambda r: r['e2e_ms']['p99']):.2f} ms; "
              f"ekf_node CPU {med(lambda r: r['ekf_cpu_percent']):.1f} %", flush=True)
    if args.json:
        args.json.write_text(json.dumps({'machine': describe(), 'runs': runs}, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
