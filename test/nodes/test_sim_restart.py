"""The real simulator process killed (SIGKILL of its PID) and restarted under a live ekf_node.

``sim_node`` runs as its own process (the ``cog_identification`` scenario, seed 101, real time,
wall-clock stamps, reliable inputs), as does ``ekf_node``; both in this module's ROS domain on
loopback. After ~3 s of samples the test sends SIGKILL to the simulator's PID (no clean DDS
shutdown), waits DOWN s (longer than ekf_node's stale_timeout) and starts a new ``sim_node``
process, whose stamps start again at the wall clock of its start: a forward gap of the stamps
while the scenario starts over from straight running at 18 m/s.

Asserted: ekf_node survives (exit 0 at SIGTERM, no traceback); /diagnostics reports the dead
simulator (WARN ``no data on`` its topics after topic_timeout, then ERROR ``stale``), counts the
stamp gap, and is OK ``running`` again after the restart; every sample of the second run is
estimated once, in order; and the state error over the second half of the second run is within
FACTOR of a fresh in-memory Estimator's on the same samples (the accuracy recovers).
"""
import math
import signal
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from vehicle_estimator import config as estimator_config
from vehicle_estimator import interface as I
from vehicle_estimator.estimator import Estimator
from vehicle_estimator.nodes.launch import NodeProcess
from .reference import sample_inputs

from .test_nodes_live import STATES, Observer, distinct_reports

pytestmark = [pytest.mark.ros, pytest.mark.filterwarnings('ignore::DeprecationWarning:lark')]

ROOT = Path(__file__).resolve().parents[2]
EKF_PARAMS = ROOT / 'config' / 'ekf_node.yaml'
SIM_PARAMS = ROOT / 'config' / 'sim_node.yaml'
SCENARIO, SEED, T = 'cog_identification', 101, 0.02
RUN1_SAMPLES = 150                 # estimates of the first run before the kill (3 s)
DOWN = 3.0                         # s between the kill and the restart (> STALE_TIMEOUT)
DURATION2 = 6.0                    # s, the second run (301 samples)
TAIL = range(150, 301)             # accuracy compared here (second half of the second run)
FACTOR = 2.0                       # tail RMS <= FACTOR x the fresh in-memory run's (+ a small floor)
SYNC_TIMEOUT, TOPIC_TIMEOUT, STALE_TIMEOUT = 0.3, 1.0, 2.5
USED = (I.TOPIC_ACCEL_FRONT, I.TOPIC_ACCEL_REAR, I.TOPIC_STEER, I.TOPIC_WHEEL_SPEEDS)   # the gyro is unused


@pytest.fixture(scope='module')
def reference():
    """The second run's scenario through a fresh Estimator in this process (same inputs, same noise)."""
    from vehicle_source_sim import default_config_path, load_config, simulate

    params, layout, noise = load_config(default_config_path())
    sim = simulate(SCENARIO, seed=SEED, duration=DURATION2, T=T, params=params, sensors=layout, noise=noise)
    est = Estimator(estimator_config.load(ROOT / 'config' / 'estimator.yaml'))
    channels = [I.SENSOR_CHANNELS[n] for n in est.sensor_names]
    states = []
    for k in range(sim.N):
        y, steer, w = sample_inputs(I.sim_sample_messages(sim, k, k * 20_000_000), channels, I.STEER_CHANNEL,
                                    I.WHEEL_CHANNELS['front_left'], I.WHEEL_CHANNELS['front_right'])
        e = est.step(y, steer, w)
        states.append([e.states[f] for f in STATES])
    truth = np.array([[sim.truth[f][k] for f in STATES] for k in range(sim.N)])
    return SimpleNamespace(N=sim.N, states=np.array(states), truth=truth)


def sim_node(env, logs, name, duration):
    return NodeProcess('sim_node', env, [
        '--params-file', str(SIM_PARAMS), '-p', f'scenario:={SCENARIO}', '-p', f'seed:={SEED}',
        '-p', f'duration:={duration}', '-p', 'reliable_inputs:=true', '-p', 'input_queue_depth:=1000',
        '-p', 'min_subscribers:=1', '-p', 'min_ground_truth_subscribers:=1'], log=logs / f'{name}.log', cwd=ROOT)


@pytest.fixture(scope='module')
def run(ros_env, rclpy_context, tmp_path_factory):
    logs = tmp_path_factory.mktemp('logs')
    obs = Observer(rclpy_context)
    ekf = NodeProcess('ekf_node', ros_env, [
        '--params-file', str(EKF_PARAMS), '-p', 'input_reliability:=reliable',
        '-p', f'sync_timeout:={SYNC_TIMEOUT}', '-p', f'topic_timeout:={TOPIC_TIMEOUT}',
        '-p', f'stale_timeout:={STALE_TIMEOUT}', '-p', 'diagnostics_period:=0.2'], log=logs / 'ekf_node.log', cwd=ROOT)
    procs = {'ekf_node': ekf}
    t0 = time.monotonic()
    try:
        obs.spin_until(lambda: obs.subs[I.TOPIC_STATE].get_publisher_count() > 0, 'waiting for ekf_node', [ekf])
        procs['sim1'] = sim1 = sim_node(ros_env, logs, 'sim_node_1', 0.0)       # the whole 10 s scenario
        obs.spin_until(lambda: len(obs.received[I.TOPIC_STATE]) >= RUN1_SAMPLES, 'the first run', procs.values())
        killed_pid = sim1.pid
        rc1 = sim1.stop(signal.SIGKILL)                        # os.kill(pid, SIGKILL) of the process we started
        n_killed = len(obs.received[I.TOPIC_STATE])
        t_kill = time.monotonic()
        obs.spin_until(lambda: time.monotonic() - t_kill >= DOWN, 'simulator down', [ekf])
        down_diags = len(obs.diagnostics)
        last1 = I.stamp_ns(obs.received[I.TOPIC_STATE][-1]['header'])          # the first run's last estimate
        procs['sim2'] = sim2 = sim_node(ros_env, logs, 'sim_node_2', DURATION2)
        n2 = int(round(DURATION2 / T)) + 1
        obs.spin_until(lambda: sum(I.stamp_ns(m['header']) > last1 for m in obs.received[I.TOPIC_STATE][n_killed:])
                       >= n2, 'the second run', [ekf, sim2], timeout=60)
        run2_diags = len(obs.diagnostics)       # after this the simulator waits for acknowledgements, then exits
        obs.spin_until(lambda: sim2.poll() is not None, 'the second simulator to exit', [ekf, sim2], timeout=30)
        truth2 = [m for m in obs.received[I.TOPIC_GROUND_TRUTH][n_killed:]]
        obs.spin_until(lambda: obs.received[I.TOPIC_STATE] and truth2
                       and obs.received[I.TOPIC_STATE][-1]['header'] == truth2[-1]['header'], 'the last estimates',
                       [ekf], timeout=10)
        n_diag = len(obs.diagnostics)
        obs.spin_until(lambda: len(obs.diagnostics) > n_diag + 1, 'the last diagnostics', [ekf], timeout=10)
        alive = ekf.poll() is None
        rc = ekf.stop(signal.SIGTERM)
        yield SimpleNamespace(received=list(obs.received[I.TOPIC_STATE]), truth=list(obs.received[I.TOPIC_GROUND_TRUTH]),
                              diags=list(obs.diagnostics), down_diags=down_diags, run2_diags=run2_diags, alive=alive, rc=rc, log=ekf.output(),
                              rc1=rc1, killed_pid=killed_pid, sim2_rc=sim2.poll(), wall=time.monotonic() - t0,
                              sim1_log=sim1.output())
    finally:
        for p in procs.values():
            p.stop(signal.SIGTERM)
        obs.close()


def split(messages, run):
    """(first run, second run) of a topic's messages: the second starts at the stamp gap of the restart."""
    stamps = [I.stamp_ns(m['header']) for m in messages]
    cut = next(i for i in range(1, len(stamps)) if stamps[i] - stamps[i - 1] > DOWN * 1e9 / 2)
    return messages[:cut], messages[cut:]


def test_the_killed_simulator_was_killed_and_ekf_node_survived(run):
    print(f'wall time of the run: {run.wall:.1f} s')
    assert run.rc1 == -signal.SIGKILL, run.rc1                  # died of our SIGKILL, not a clean exit
    assert 'stopped at sample' not in run.sim1_log               # no clean shutdown of the simulator
    assert run.sim2_rc == 0
    assert run.alive and run.rc == 0, run.log[-3000:]
    assert 'Traceback' not in run.log


def test_the_dead_simulator_is_reported_warn_then_error_then_ok_again(run):
    seen = distinct_reports(run.diags)
    down = run.diags[:run.down_diags]
    warn = [x for x in down if x.level == 1 and x.message.startswith('no data on')]
    error = [x for x in down if x.level == 2 and x.message.startswith('stale:')]
    assert warn and error, seen
    for t in USED:
        assert t in warn[0].message and t in error[-1].message, (t, warn[0].message, error[-1].message)
        assert t in error[-1].values['sensors_stale']
    assert 'no sample processed' in error[-1].message
    # WARN before ERROR, and OK again once the new simulator publishes
    assert run.diags.index(warn[0]) < run.diags.index(error[0])
    # OK again with the new simulator's samples, and OK while they flow (after its end the node
    # rightly reports the silence again)
    after = run.diags[run.down_diags:run.run2_diags]
    first_ok = next(i for i, x in enumerate(after) if x.level == 0 and x.message == 'running')
    assert first_ok < len(after) - 5, seen
    assert all(x.level == 0 for x in after[first_ok:]), [(x.level, x.message) for x in after[first_ok:]]


def test_the_stamp_gap_is_counted_and_every_sample_of_the_new_run_estimated_once(run, reference):
    first, second = split(run.received, run)
    truth1, truth2 = split(run.truth, run)
    stamps2 = [I.stamp_ns(m['header']) for m in second]
    assert stamps2 == [I.stamp_ns(m['header']) for m in truth2]           # in order, once each
    assert len(stamps2) == reference.N
    assert all(math.isfinite(m[f]) for m in run.received for f in STATES)
    d = run.diags[-1].values
    gap = (stamps2[0] - I.stamp_ns(first[-1]['header'])) / 1e9
    print({k: d[k] for k in ('samples_processed', 'samples_missed_stamp_gaps', 'samples_incomplete', 'sync_timeouts',
                             'resets', 'time_jumps')}, f'stamp gap {gap:.2f} s')
    assert gap > DOWN
    # what the first run published after its last estimate and the gap itself are counted as missed
    assert int(d['samples_missed_stamp_gaps']) >= round(gap / T) - 1 - 5
    assert int(d['samples_processed']) == len(run.received)
    assert int(d['time_jumps']) == 0 and int(d['resets']) == 0                     # forward: no rule, no reset


def test_accuracy_recovers_after_the_restart(run, reference):
    _, second = split(run.received, run)
    est = np.array([[m[f] for f in STATES] for m in second])
    tail = list(TAIL)
    rms = np.sqrt(np.mean((est[tail] - reference.truth[tail]) ** 2, axis=0))
    ref = np.sqrt(np.mean((reference.states[tail] - reference.truth[tail]) ** 2, axis=0))
    floor = {'u': 0.02, 'v': 0.01, 'p': 0.01, 'r': 0.005, 'roll': 0.002, 'sideslip': 0.001}
    report = {f: (round(float(a), 4), round(float(b), 4)) for f, a, b in zip(STATES, rms, ref)}
    print('tail RMS after the restart (node, fresh in-memory run):', report)
    for f, a, b in zip(STATES, rms, ref):
        assert a <= FACTOR * b + floor[f], (f, report)
