"""Fault injection into a live ekf_node (its own process, loopback, this module's ROS domain).

The simulator is played by this process: a publisher node that replays a ``SimResult`` through
``interface.sim_sample_messages`` at real time (50 Hz), so that every fault is placed exactly and
the run is deterministic. In one run of about 20 s:

1. a clean first pass (samples 0..PASS1), then the "simulator" is killed (its node destroyed,
   1 s of silence) and restarted (a new node, stamps from the start again): a backwards time jump;
2. in the second pass the rear accelerometer topic is silent for DROPOUT seconds (WARN, then
   ERROR naming it; the filter runs predict-only for its elements),
3. then outliers into one accelerometer (ay_front: +15 m/s^2 spikes, caught by the innovation
   gate of a gated copy of the shipped configuration, and absurd 1e4 m/s^2 ones, caught by the
   physical range), then duplicated and swapped (out-of-order) messages.

Asserted: the node survives (and saves its learned parameters at SIGTERM), reports each event on
``/diagnostics``, and its state error over the tail of the second pass is within FACTOR of the
clean in-memory run's over the same samples.

A second run (``burst``, default node settings, best-effort inputs) sends 2 s at 50 Hz, 3 s at
500 Hz (10x real time) and 2 s at 50 Hz: the synchroniser stays bounded, memory does not grow and
the node is not behind at the end.
"""
import math
import shutil
import signal
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from vehicle_estimator import config as estimator_config
from vehicle_estimator import interface as I
from vehicle_estimator.estimator import Estimator
from vehicle_estimator.model import native
from vehicle_estimator.nodes.launch import NodeProcess
from .reference import sample_inputs

from .test_nodes_live import STATES, Observer, distinct_reports

pytestmark = [pytest.mark.ros, pytest.mark.filterwarnings('ignore::DeprecationWarning:lark')]

ROOT = Path(__file__).resolve().parents[2]
EKF_PARAMS = ROOT / 'config' / 'ekf_node.yaml'
SCENARIO, SEED = 'cog_identification', 101
START = 1000.0
T = 0.02
RATE = 50.0                        # samples per wall second (real time)
PASS1 = 300                        # samples of the first pass (6 s), then the restart
INPUT_DROP = range(200, 260)                    # pass 1: steer silent for 1.2 s (input_timeout 0.5 s)
INPUT_TIMEOUT = 0.5
KILLED = 1.5                       # s of silence while the "simulator" restarts
DROP_TOPIC = I.TOPIC_ACCEL_REAR
DROP = range(50, 50 + int(4.0 * RATE))          # pass 2: rear accelerometer silent for 4 s
SPIKES = range(290, 340, 5)                     # pass 2: ay_front + 15 m/s^2 (gate)
ABSURD = range(292, 340, 10)                    # pass 2: ay_front = 1e4 m/s^2 (physical range)
DUPLICATES = range(350, 370)                    # pass 2: every message twice
SWAPPED = range(370, 390, 2)                    # pass 2: sample k+1 published before k
TAIL = range(420, 501)                          # accuracy compared here
FACTOR = 2.0                                    # tail RMS <= FACTOR x clean RMS (+ a small floor)
TIMEOUT = 60.0
# a sync timeout that rides out a loaded 2-core machine; topic and stale timeouts above it
SYNC_TIMEOUT, TOPIC_TIMEOUT, STALE_TIMEOUT = 0.3, 1.0, 2.5


def stamp_ns(k):
    return int(round(START * 1e9)) + int(round(k * T * 1e9))


@pytest.fixture(scope='module')
def scenario(tmp_path_factory):
    from vehicle_source_sim import default_config_path, load_config, simulate

    params, layout, noise = load_config(default_config_path())
    sim = simulate(SCENARIO, seed=SEED, T=T, params=params, sensors=layout, noise=noise)
    # the shipped configuration with the innovation gate on
    folder = tmp_path_factory.mktemp('config')
    data = yaml.safe_load((ROOT / 'config' / 'estimator.yaml').read_text())
    data['noise']['file'] = str((ROOT / 'config' / data['noise']['file']).resolve())
    data['filter']['gate_probability'] = 0.9999
    cfg_path = folder / 'estimator_gated.yaml'
    cfg_path.write_text(yaml.safe_dump(data, sort_keys=False))
    cfg = estimator_config.load(cfg_path)
    est = Estimator(cfg)
    channels = [I.SENSOR_CHANNELS[n] for n in est.sensor_names]
    clean = []
    for k in range(sim.N):
        y, steer, w = sample_inputs(I.sim_sample_messages(sim, k, stamp_ns(k)), channels, I.STEER_CHANNEL,
                                    I.WHEEL_CHANNELS['front_left'], I.WHEEL_CHANNELS['front_right'])
        e = est.step(y, steer, w)
        clean.append([e.states[f] for f in STATES])
    truth = np.array([[sim.truth[f][k] for f in STATES] for k in range(sim.N)])
    return SimpleNamespace(sim=sim, N=sim.N, cfg=cfg, cfg_path=cfg_path, clean=np.array(clean), truth=truth)


class FakeSimulator:
    """Publishes the input messages of a SimResult, one node per 'process' (restart = a new node)."""

    def __init__(self, context, executor, name):
        from rclpy.node import Node

        from vehicle_estimator.nodes.messages import fill, message_class
        from vehicle_estimator.nodes.ros import reliable_qos

        self.fill, self.executor = fill, executor
        self.node = Node(name, context=context)
        self.classes = {t: message_class(I.MESSAGE_TYPES[t]) for t in I.INPUT_TOPICS}
        self.pubs = {t: self.node.create_publisher(self.classes[t], t, reliable_qos(1000)) for t in I.INPUT_TOPICS}
        executor.add_node(self.node)

    def matched(self):
        return all(p.get_subscription_count() > 0 for p in self.pubs.values())

    def publish(self, msgs, skip=()):
        for t in I.INPUT_TOPICS:
            if t not in skip:
                self.pubs[t].publish(self.fill(self.classes[t](), msgs[t]))

    def close(self):
        self.executor.remove_node(self.node)
        self.node.destroy_node()


def held_samples():
    """Samples of INPUT_DROP after the steer hold of input_timeout: the estimate is held (not stepped)."""
    return len([k for k in INPUT_DROP if (k - INPUT_DROP.start + 1) * T > INPUT_TIMEOUT + 1e-9])


def faulty_messages(sim, k, faults=True):
    msgs = I.sim_sample_messages(sim, k, stamp_ns(k))
    if not faults:
        return msgs
    acc = msgs[I.TOPIC_ACCEL_FRONT]['linear_acceleration']
    if k in ABSURD:
        acc['y'] = 1e4
    elif k in SPIKES:
        acc['y'] += 15.0
    return msgs


@pytest.fixture(scope='module')
def run(ros_env, rclpy_context, scenario, tmp_path_factory):
    logs = tmp_path_factory.mktemp('logs')
    params_file = tmp_path_factory.mktemp('learned') / 'learned.yaml'
    obs = Observer(rclpy_context)
    events = []                    # (wall time, what) of the injected faults
    ekf = NodeProcess('ekf_node', ros_env, [
        '--params-file', str(EKF_PARAMS), '-p', f'config:={scenario.cfg_path}', '-p', 'input_reliability:=reliable',
        '-p', f'sync_timeout:={SYNC_TIMEOUT}', '-p', f'topic_timeout:={TOPIC_TIMEOUT}', '-p', f'stale_timeout:={STALE_TIMEOUT}',
        '-p', f'input_timeout:={INPUT_TIMEOUT}', '-p', 'diagnostics_period:=0.2', '-p', f'parameters_file:={params_file}', '-p', 'save_period:=2.0'],
        log=logs / 'ekf_node.log', cwd=ROOT)
    sim = None
    t_start = time.monotonic()
    try:
        obs.spin_until(lambda: all(obs.subs[t].get_publisher_count() > 0 for t in (I.TOPIC_STATE,)),
                       'waiting for the EKF outputs', [ekf])

        def start_sim(name):
            s = FakeSimulator(rclpy_context, obs.executor, name)
            obs.spin_until(s.matched, 'waiting for the EKF node on every input topic', [ekf])
            return s

        def play(samples, skip_at=lambda k: (), faults=True):
            next_t = time.monotonic()
            for item in samples:
                ks = item if isinstance(item, tuple) else (item,)
                for k in ks:
                    sim.publish(faulty_messages(scenario.sim, k, faults), skip=skip_at(k))
                next_t += len(ks) / RATE
                obs.spin_until(lambda: time.monotonic() >= next_t, 'publishing', [ekf])

        sim = start_sim('fault_sim_1')
        events.append((time.monotonic(), 'pass 1'))
        play(range(PASS1), lambda k: (I.TOPIC_STEER,) if k in INPUT_DROP else (), faults=False)
        obs.spin_until(lambda: obs.received[I.TOPIC_STATE] and I.stamp_ns(obs.received[I.TOPIC_STATE][-1]['header'])
                       == stamp_ns(PASS1 - 1), 'pass 1 estimates', [ekf], timeout=10)
        sim.close()                                           # the simulator is killed ...
        events.append((time.monotonic(), 'killed'))
        t_kill = time.monotonic()
        obs.spin_until(lambda: time.monotonic() - t_kill >= KILLED, 'simulator down', [ekf])
        sim = start_sim('fault_sim_2')                        # ... and restarted: stamps from START again
        events.append((time.monotonic(), 'restarted'))
        order = []
        k = 0
        while k < scenario.N:
            if k in SWAPPED and k + 1 < scenario.N:
                order.append((k + 1, k))
                k += 2
            elif k in DUPLICATES:
                order.append((k, k))
                k += 1
            else:
                order.append(k)
                k += 1
        times = {}

        def skip_at(k):
            if k == DROP.start:
                times['drop_start'] = time.monotonic()
            if k == DROP.stop:
                times['drop_end'] = time.monotonic()
            return (DROP_TOPIC,) if k in DROP else ()
        play(order, skip_at)
        obs.spin_until(lambda: obs.diagnostics and int(obs.diagnostics[-1].values['samples_processed'])
                       >= PASS1 - held_samples() + scenario.N - len(SWAPPED), 'the last samples processed', [ekf], timeout=10)
        received = list(obs.received[I.TOPIC_STATE])
        parameters = list(obs.received[I.TOPIC_PARAMETERS])
        diags = list(obs.diagnostics)
        alive = ekf.poll() is None
        rc = ekf.stop(signal.SIGTERM)
        yield SimpleNamespace(received=received, parameters=parameters, diags=diags, alive=alive, rc=rc, log=ekf.output(),
                              params_file=params_file, times=times, events=events,
                              wall=time.monotonic() - t_start)
    finally:
        ekf.stop(signal.SIGTERM)
        if sim is not None:
            try:
                sim.close()
            except Exception:  # noqa: BLE001 - already closed
                pass
        obs.close()


def second_pass(received):
    stamps = [I.stamp_ns(m['header']) for m in received]
    cut = next(i for i in range(1, len(stamps)) if stamps[i] < stamps[i - 1])
    return received[:cut], received[cut:]


def test_the_node_survives_and_processes_every_sample_once(run, scenario):
    assert run.alive and run.rc == 0, run.log[-3000:]
    assert 'Traceback' not in run.log
    first, second = second_pass(run.received)
    held = set(range(INPUT_DROP.stop - held_samples(), INPUT_DROP.stop))
    assert [I.stamp_ns(m['header']) for m in first] == [stamp_ns(k) for k in range(PASS1) if k not in held]
    # in stamp order, once each: duplicates dropped; of a swapped pair the older sample, which
    # comes second, is out of order on every topic (the replay's rule): dropped, not stepped
    assert [I.stamp_ns(m['header']) for m in second] == [stamp_ns(k) for k in range(scenario.N) if k not in SWAPPED]
    for m in run.received:
        assert all(math.isfinite(m[f]) for f in STATES)
    d = run.diags[-1].values
    used = (I.TOPIC_ACCEL_FRONT, I.TOPIC_ACCEL_REAR, I.TOPIC_STEER, I.TOPIC_WHEEL_SPEEDS)   # the gyro is unused
    assert int(d['messages_duplicate']) == len(DUPLICATES) * len(used)
    assert int(d['messages_late_dropped']) == 0
    assert int(d['messages_out_of_order']) == len(SWAPPED) * len(used)
    expected = 'native code' if shutil.which(native.compiler()[0]) else 'tape interpreter'
    assert d['jacobians'] == f'forward mode, {expected}'


def test_restart_is_a_time_jump_reset_keeping_the_learned_parameters(run, scenario):
    d = run.diags[-1].values
    assert int(d['time_jumps']) == 1 and int(d['resets']) == 1, d
    assert d['last_time_jump'] == f'{stamp_ns(PASS1 - 1) / 1e9:.3f} -> {START:.3f}'
    reports = [x for x in run.diags if x.message.startswith('filter reset: time jump back')
               or 'filter reset: time jump back' in x.message]
    assert reports and all(x.level == 1 for x in reports), [(x.level, x.message) for x in run.diags]
    # the silence while the simulator was down was reported first
    killed = [x for x in run.diags if 'no data on' in x.message and int(x.values['time_jumps']) == 0]
    assert killed
    # parameters kept: the second pass starts from where the first ended, not from the configuration
    first, second = second_pass(run.parameters)
    for i, a in enumerate(scenario.cfg.adapted):
        end, again = first[-1]['parameters'][i], second[0]['parameters'][i]
        assert abs(again['value'] - end['value']) < 0.5 * end['std'], (a.name, again, end)
        assert abs(end['value'] - a.initial) > 0.1, (a.name, end, a.initial)


def test_dropout_is_reported_warn_then_error_and_estimation_resumes(run):
    during = [x for x in run.diags if DROP_TOPIC in x.values.get('sensor_timeouts', '')]
    warn = [x for x in during if x.level == 1 and f'no data on {DROP_TOPIC}' in x.message]
    error = [x for x in during if x.level == 2 and f'stale: {DROP_TOPIC} silent' in x.message]
    assert warn and error, [(x.level, x.message) for x in run.diags]
    assert DROP_TOPIC in error[0].values['sensors_stale']
    # no other topic reported while the simulator ran, and after the dropout the node is OK again
    i_last = max(i for i, x in enumerate(run.diags) if x in during)
    assert any(x.level == 0 and x.message == 'running' for x in run.diags[i_last:])
    assert int(run.diags[-1].values['samples_incomplete']) >= len(DROP) - 1


def test_missing_steer_holds_the_input_then_the_estimate_and_reports_it(run):
    held = [x for x in run.diags if x.values['estimate_held'] == 'True']
    assert held and all('estimate held: steer / wheel speed missing' in x.message and x.level >= 1 for x in held)
    assert all(int(x.values['time_jumps']) == 0 for x in held)             # in pass 1
    d = run.diags[-1].values
    assert int(d['samples_held_no_input']) == held_samples()


def test_events_in_order(run):
    """The sequence of distinct /diagnostics reports (printed with -s: the source of docs/ekf_node.md's fault table)."""
    seen = distinct_reports(run.diags)
    print({k: run.diags[-1].values[k] for k in (
        'samples_processed', 'samples_incomplete', 'samples_held_no_input', 'messages_late_dropped',
        'messages_duplicate', 'messages_out_of_order', 'sync_timeouts', 'measurements_rejected',
        'measurements_nonfinite', 'measurements_out_of_range', 'resets', 'time_jumps', 'parameters_saved')})
    print(f'wall time of the run: {run.wall:.1f} s')
    levels = [lv for lv, _ in seen]
    assert 1 in levels and 2 in levels and seen[-1][0] in (0, 1, 2)


def test_outliers_are_rejected_and_counted(run):
    d = run.diags[-1].values
    assert int(d['measurements_out_of_range']) == len(ABSURD)
    gated = len([k for k in SPIKES if k not in ABSURD])
    assert int(d['measurements_rejected']) >= gated, d


def test_accuracy_recovers_after_the_faults(run, scenario):
    _, second = second_pass(run.received)
    at = {I.stamp_ns(m['header']): m for m in second}
    est = np.array([[at[stamp_ns(k)][f] for f in STATES] for k in TAIL])
    rms = np.sqrt(np.mean((est - scenario.truth[TAIL.start:TAIL.stop]) ** 2, axis=0))
    ref = np.sqrt(np.mean((scenario.clean[TAIL.start:TAIL.stop] - scenario.truth[TAIL.start:TAIL.stop]) ** 2, axis=0))
    floor = {'u': 0.02, 'v': 0.01, 'p': 0.01, 'r': 0.005, 'roll': 0.002, 'sideslip': 0.001}
    report = {f: (round(float(a), 4), round(float(b), 4)) for f, a, b in zip(STATES, rms, ref)}
    print('tail RMS (faulty run, clean run):', report)
    for f, a, b in zip(STATES, rms, ref):
        assert a <= FACTOR * b + floor[f], (f, report)


def test_learned_parameters_saved_atomically_at_shutdown(run, scenario):
    from vehicle_estimator.persistence import load_parameters

    saved = load_parameters(run.params_file)
    assert set(saved) == {a.name for a in scenario.cfg.adapted}
    for a in scenario.cfg.adapted:
        assert a.lower <= saved[a.name] <= a.upper
    assert not [p for p in run.params_file.parent.iterdir() if p.suffix == '.tmp']
    assert 'learned parameters saved to' in run.log


def test_a_malformed_parameters_file_stops_the_start_with_a_clear_error(ros_env, tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('format: something else\n')
    proc = NodeProcess('ekf_node', ros_env, ['--params-file', str(EKF_PARAMS), '-p', f'parameters_file:={bad}'],
                       log=tmp_path / 'ekf.log', cwd=ROOT)
    try:
        proc.proc.wait(timeout=TIMEOUT)
    finally:
        rc = proc.stop()
    assert rc == 2
    out = proc.output()
    assert 'parameters_file' in out and 'not a learned-parameter file' in out, out


# -- a burst of 10x the rate ----------------------------------------------------------------------
BURST_RATE, BURST_S, CALM_S = 10 * RATE, 3.0, 2.0


def rss_mb(pid):
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1]) / 1024
    return math.nan


@pytest.fixture(scope='module')
def burst(ros_env, rclpy_context, scenario, tmp_path_factory):
    """Default ekf_node settings (best-effort inputs): 50 Hz for 2 s, 500 Hz
    for 3 s (stamps still T apart: 10x real time), 50 Hz for 2 s; best-effort publishers."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from vehicle_estimator.nodes.messages import fill, message_class
    from vehicle_estimator.nodes.ros import reliable_qos, sensor_qos

    logs = tmp_path_factory.mktemp('burst_logs')
    ekf = NodeProcess('ekf_node', ros_env, ['--params-file', str(EKF_PARAMS), '-p', 'diagnostics_period:=0.2'],
                      log=logs / 'ekf_node.log', cwd=ROOT)
    node = Node('burst_test', context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    state_cls = message_class(I.MESSAGE_TYPES[I.TOPIC_STATE])
    got = SimpleNamespace(stamps=[], diags=[])
    state_sub = node.create_subscription(state_cls, I.TOPIC_STATE, lambda m: got.stamps.append(
        m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec), reliable_qos(2000))

    def on_diag(msg):
        for st in msg.status:
            if st.name == 'ekf_node: filter':
                got.diags.append(SimpleNamespace(level=ord(st.level), message=st.message,
                                                 values={kv.key: kv.value for kv in st.values}))
    node.create_subscription(DiagnosticArray, I.TOPIC_DIAGNOSTICS, on_diag, reliable_qos(100))
    classes = {t: message_class(I.MESSAGE_TYPES[t]) for t in I.INPUT_TOPICS}
    pubs = {t: node.create_publisher(classes[t], t, sensor_qos(50)) for t in I.INPUT_TOPICS}

    def spin_until(cond, what, timeout=TIMEOUT):
        deadline = time.monotonic() + timeout
        while not cond():
            if ekf.poll() is not None:
                pytest.fail(f'ekf_node exited with {ekf.poll()} while {what}:\n{ekf.output()[-3000:]}')
            if time.monotonic() > deadline:
                pytest.fail(f'timed out after {timeout} s: {what}\n{ekf.output()[-2000:]}')
            executor.spin_once(timeout_sec=0.005)

    try:
        spin_until(lambda: state_sub.get_publisher_count() > 0 and all(
            p.get_subscription_count() > 0 for p in pubs.values()), 'matching')
        k, pending_max, rss = 0, 0, {}
        t0 = time.monotonic()
        for phase, rate, seconds in (('before', RATE, CALM_S), ('burst', BURST_RATE, BURST_S),
                                     ('after', RATE, CALM_S)):
            rss[phase] = rss_mb(ekf.pid)
            start, n = time.monotonic(), int(rate * seconds)
            for i in range(n):
                msgs = I.sim_sample_messages(scenario.sim, k % scenario.N, stamp_ns(k))
                for t in I.INPUT_TOPICS:
                    pubs[t].publish(fill(classes[t](), msgs[t]))
                k += 1
                next_t = start + (i + 1) / rate
                while time.monotonic() < next_t:
                    executor.spin_once(timeout_sec=max(next_t - time.monotonic(), 0.0))
                if got.diags:
                    pending_max = max(pending_max, int(got.diags[-1].values['sync_pending']))
        sent_wall = time.monotonic() - t0
        last = stamp_ns(k - 1)
        t_end = time.monotonic()
        spin_until(lambda: got.stamps and got.stamps[-1] == last, 'the last sample processed', timeout=10)
        catch_up = time.monotonic() - t_end
        rss['end'] = rss_mb(ekf.pid)
        n_diag = len(got.diags)
        spin_until(lambda: len(got.diags) > n_diag, 'the next diagnostics', timeout=5)
        yield SimpleNamespace(sent=k, stamps=list(got.stamps), diags=list(got.diags), rss=rss, catch_up=catch_up,
                              pending_max=pending_max, sent_wall=sent_wall, alive=ekf.poll() is None,
                              rc=ekf.stop(signal.SIGTERM), log=ekf.output())
    finally:
        ekf.stop(signal.SIGTERM)
        executor.shutdown()
        node.destroy_node()


def test_a_burst_of_10x_the_rate_is_bounded_and_the_node_catches_up(burst):
    d = burst.diags[-1].values
    summary = {'sent': burst.sent, 'estimates': len(burst.stamps), 'catch_up_s': round(burst.catch_up, 3),
               'sent_wall_s': round(burst.sent_wall, 2), 'rss_mb': {k: round(v, 1) for k, v in burst.rss.items()},
               'pending_max': burst.pending_max, **{k: d[k] for k in (
                   'samples_processed', 'samples_missed_stamp_gaps', 'samples_incomplete', 'messages_late_dropped',
                   'sync_overflows', 'sync_timeouts', 'resets')}}
    print('burst:', summary)
    assert burst.alive and burst.rc == 0, burst.log[-3000:]
    assert 'Traceback' not in burst.log
    # bounded: the timeline holds a few samples per topic (the newest before the last step and
    # what came after it), memory does not grow
    assert burst.pending_max <= 50, summary
    assert burst.rss['end'] - burst.rss['before'] < 30, summary
    # not behind unboundedly: the last sample is out soon after the last message (on an idle machine
    # at once; when the CPU is shared the node lags by at most its input queues, 200 messages each)
    assert burst.catch_up < 3.0, summary
    # outputs in stamp order, each once; what was not processed is accounted for as stamp gaps
    assert burst.stamps == sorted(set(burst.stamps)), summary
    assert int(d['samples_processed']) + int(d['samples_missed_stamp_gaps']) >= 0.98 * burst.sent, summary


LOCKED = range(100, 250)           # the steering report stuck at 10 rad for 3 s (its limit switched off)


@pytest.fixture(scope='module')
def lost(ros_env, rclpy_context, scenario, tmp_path_factory):
    """The scenario at real time with a steer lock the filter is not protected from: it diverges."""
    folder = tmp_path_factory.mktemp('lost')
    data = yaml.safe_load(scenario.cfg_path.read_text())
    data['input_limits'] = {'steer': None}
    cfg_path = folder / 'no_steer_limit.yaml'
    cfg_path.write_text(yaml.safe_dump(data, sort_keys=False))
    obs = Observer(rclpy_context)
    ekf = NodeProcess('ekf_node', ros_env, ['--params-file', str(EKF_PARAMS), '-p', f'config:={cfg_path}',
                                            '-p', 'input_reliability:=reliable', '-p', 'diagnostics_period:=0.2'],
                      log=folder / 'ekf_node.log', cwd=ROOT)
    sim = None
    try:
        obs.spin_until(lambda: obs.subs[I.TOPIC_STATE].get_publisher_count() > 0, 'waiting for the EKF outputs', [ekf])
        sim = FakeSimulator(rclpy_context, obs.executor, 'lost_sim')
        obs.spin_until(sim.matched, 'waiting for the EKF node on every input topic', [ekf])
        next_t = time.monotonic()
        for k in range(scenario.N):
            msgs = I.sim_sample_messages(scenario.sim, k, stamp_ns(k))
            if k in LOCKED:
                msgs[I.TOPIC_STEER]['angle'] = 10.0
            sim.publish(msgs)
            next_t += 1 / RATE
            obs.spin_until(lambda: time.monotonic() >= next_t, 'publishing', [ekf])
        last = stamp_ns(scenario.N - 1)
        obs.spin_until(lambda: obs.received[I.TOPIC_STATE] and I.stamp_ns(obs.received[I.TOPIC_STATE][-1]['header'])
                       == last, 'the last estimate', [ekf], timeout=10)
        n = len(obs.diagnostics)
        obs.spin_until(lambda: len(obs.diagnostics) > n + 1, 'the diagnostics after the last sample', [ekf], timeout=5)
        yield SimpleNamespace(received=list(obs.received[I.TOPIC_STATE]), diags=list(obs.diagnostics),
                              alive=ekf.poll() is None, log=ekf.output())
    finally:
        ekf.stop(signal.SIGTERM)
        if sim is not None:
            sim.close()
        obs.close()


def test_a_diverged_node_reports_error_then_recovers(lost, scenario):
    assert lost.alive, lost.log[-3000:]
    reports = distinct_reports(lost.diags)
    diverged = [i for i, (level, message) in enumerate(reports) if level == 2 and 'diverged' in message]
    assert diverged, reports
    assert reports[-1] == (0, 'running'), reports
    last = lost.diags[-1].values
    assert int(last['divergences']) >= 1 and last['consistency'] == 'consistent', last
    # within 1 m/s of the truth 2 s after the clean steering report is back
    by_stamp = {I.stamp_ns(m['header']): m for m in lost.received}
    u = STATES.index('u')
    after = [k for k in range(LOCKED.stop + int(2.0 / T), scenario.N) if stamp_ns(k) in by_stamp]
    assert len(after) > 0.9 * (scenario.N - LOCKED.stop - int(2.0 / T))
    err = [abs(by_stamp[stamp_ns(k)]['u'] - scenario.truth[k, u]) for k in after]
    assert max(err) < 1.0, max(err)
