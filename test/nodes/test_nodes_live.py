"""sim_node and ekf_node as separate processes on loopback, checked against the in-memory pipeline.

One run of the CoG-identification scenario, 5x faster than real time with /clock (the EKF node
on use_sim_time), recorded by the recorder process; then the bag played back into the EKF node,
the services, and clean shutdown on SIGTERM/SIGINT. The same scenario run through ``Estimator``
in this process is the reference: same stamps and inputs, so the node's estimates must be the
same numbers.

The inputs go reliably here (``reliable_inputs``, ``input_reliability: reliable``, history for
the whole run on both sides (``input_queue_depth``), a sync timeout longer than Fast DDS's 3 s heartbeat that triggers repairs): the
default sensor-data QoS is best effort, which on a starved CPU (a busy 2-core CI machine, 5x real
time) loses samples, and this test checks the nodes, not the transport. ``make demo`` runs the
default QoS live.
"""
import math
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
from vehicle_estimator.nodes.launch import NodeProcess
from .reference import observed, sample_inputs, spin_until

pytestmark = [pytest.mark.ros, pytest.mark.filterwarnings('ignore::DeprecationWarning:lark')]

ROOT = Path(__file__).resolve().parents[2]
EKF_PARAMS = ROOT / 'config' / 'ekf_node.yaml'
SIM_PARAMS = ROOT / 'config' / 'sim_node.yaml'
SCENARIO, SEED, SPEEDUP = 'cog_identification', 101, 5.0
START = 1000.0                     # s, first stamp (and /clock)
T = 0.02
TIMEOUT = 60.0                     # s, for start-up + discovery (each ~2 s here)
OUTPUTS = (I.TOPIC_STATE, I.TOPIC_PARAMETERS, I.TOPIC_TYRE_LOADS, I.TOPIC_INNOVATIONS)
STATES = ('u', 'v', 'p', 'r', 'roll', 'sideslip')
#: Fields that are NaN / inf in the estimator's outputs by the contract (README).
CONTRACT_NONFINITE = {'pitch', 'heave', 'gate'}


def distinct_reports(diags):
    """The sequence of distinct (level, message) /diagnostics reports, printed (seen with -s)."""
    seen = []
    for x in diags:
        if not seen or seen[-1] != (x.level, x.message):
            seen.append((x.level, x.message))
    for level, message in seen:
        print(f'  {level} {message}')
    return seen


def stamp_ns(k):
    return int(round(START * 1e9)) + int(round(k * T * 1e9))


@pytest.fixture(scope='module')
def reference():
    """The scenario through Estimator in this process, message dicts in and out."""
    from vehicle_source_sim import default_config_path, load_config, simulate

    params, layout, noise = load_config(default_config_path())
    sim = simulate(SCENARIO, seed=SEED, T=T, params=params, sensors=layout, noise=noise)
    cfg = estimator_config.load(ROOT / 'config' / 'estimator.yaml')
    est = Estimator(cfg)
    bounds = {a.name: (a.lower, a.upper) for a in cfg.adapted}
    channels = [I.SENSOR_CHANNELS[n] for n in est.sensor_names]
    outputs, inputs = {}, {}
    for k in range(sim.N):
        msgs = I.sim_sample_messages(sim, k, stamp_ns(k))
        inputs[stamp_ns(k)] = msgs
        y, steer, w = sample_inputs(msgs, channels, I.STEER_CHANNEL, I.WHEEL_CHANNELS['front_left'],
                                    I.WHEEL_CHANNELS['front_right'])
        outputs[stamp_ns(k)] = I.estimate_messages(est.step(y, steer, w), stamp_ns(k), bounds)
    truth = np.array([[sim.truth[f][k] for f in STATES] for k in range(sim.N)])
    return SimpleNamespace(sim=sim, N=sim.N, cfg=cfg, outputs=outputs, inputs=inputs, truth=truth)


class Observer:
    """This process's node: the EKF outputs, ground truth and diagnostics, as plain dicts."""

    def __init__(self, context):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        from vehicle_estimator.nodes.messages import message_class, to_dict
        from vehicle_estimator.nodes.ros import reliable_qos

        self.node = Node('nodes_test_observer', context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.to_dict = to_dict
        self.received = {t: [] for t in (*OUTPUTS, I.TOPIC_GROUND_TRUTH)}
        self.diagnostics = []
        qos = reliable_qos(2000)
        self.subs = {t: self.node.create_subscription(message_class(I.MESSAGE_TYPES[t]), t,
                                                      lambda m, t=t: self.received[t].append(to_dict(m)), qos)
                     for t in self.received}
        self.node.create_subscription(DiagnosticArray, I.TOPIC_DIAGNOSTICS, self._on_diag, reliable_qos(100))

    def _on_diag(self, msg):
        for st in msg.status:
            if st.name == 'ekf_node: filter':
                values = {kv.key: kv.value for kv in st.values}
                self.diagnostics.append(SimpleNamespace(level=ord(st.level), message=st.message, values=values,
                                                        stamp=msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9))

    def clear(self):
        for v in self.received.values():
            v.clear()
        self.diagnostics.clear()

    def by_stamp(self, topic):
        return {I.stamp_ns(m['header']): m for m in self.received[topic]}

    def processed(self):
        return int(self.diagnostics[-1].values['samples_processed']) if self.diagnostics else -1

    def spin_until(self, cond, what, procs=(), timeout=TIMEOUT):
        spin_until(self.executor, cond, what, procs, timeout, lambda: observed(self))

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()


# diagnostics every 0.2 s: the run lasts ~2 s of wall time, and with the default 1 s period a
# loaded machine can process all of it between two reports (none then falls "during" the run)
EKF_ARGS = ['--params-file', str(EKF_PARAMS), '-p', 'use_sim_time:=true', '-p', 'input_reliability:=reliable',
            '-p', 'input_queue_depth:=1000', '-p', 'sync_timeout:=5.0', '-p', 'topic_timeout:=10.0',
            '-p', 'diagnostics_period:=0.2']


def sim_args(*extra):
    return ['--params-file', str(SIM_PARAMS), '-p', f'scenario:={SCENARIO}', '-p', f'seed:={SEED}',
            '-p', 'duration:=0.0', '-p', f'start_time:={START}', *extra]


@pytest.fixture(scope='module')
def system(ros_env, rclpy_context, reference, tmp_path_factory):
    logs = tmp_path_factory.mktemp('logs')
    bag = tmp_path_factory.mktemp('bags') / 'live'
    obs = Observer(rclpy_context)
    procs = {}
    try:
        procs['ekf_node'] = NodeProcess('ekf_node', ros_env, EKF_ARGS, log=logs / 'ekf_node.log', cwd=ROOT)
        procs['recorder'] = NodeProcess('recorder', ros_env, args=['-o', str(bag), '--qos', 'reliable',
                                                                   *I.INPUT_TOPICS, I.TOPIC_GROUND_TRUTH],
                                        log=logs / 'recorder.log', cwd=ROOT)
        obs.spin_until(lambda: all(obs.subs[t].get_publisher_count() > 0 for t in OUTPUTS),
                       'waiting for the EKF outputs', procs.values())
        t0 = time.monotonic()
        # inputs: the EKF node and the recorder; ground truth: the recorder and this process
        procs['sim_node'] = NodeProcess('sim_node', ros_env, sim_args(
            '-p', 'real_time:=false', '-p', f'speedup:={SPEEDUP}', '-p', 'publish_clock:=true',
            '-p', 'min_subscribers:=2', '-p', 'min_ground_truth_subscribers:=2',
            '-p', 'reliable_inputs:=true', '-p', 'input_queue_depth:=1000'),
            log=logs / 'sim_node.log', cwd=ROOT)
        obs.spin_until(lambda: procs['sim_node'].poll() is not None, 'running the scenario', procs.values())
        obs.spin_until(lambda: len(obs.received[I.TOPIC_STATE]) >= reference.N, 'waiting for the last estimates',
                       procs.values(), timeout=10)
        obs.spin_until(lambda: obs.processed() >= reference.N, 'waiting for diagnostics', procs.values(), timeout=10)
        run = SimpleNamespace(obs=obs, procs=procs, bag=bag, logs=logs, wall=time.monotonic() - t0,
                              received={t: list(v) for t, v in obs.received.items()},
                              diagnostics=list(obs.diagnostics),
                              ekf_cpu=procs['ekf_node'].cpu_seconds())
        yield run
    finally:
        for p in procs.values():
            p.stop(signal.SIGTERM)
        obs.close()


def by_stamp(messages):
    return {I.stamp_ns(m['header']): m for m in messages}


def flat(d, prefix=''):
    """Leaf values of a message dict: {'parameters.0.value': 0.3, ...}."""
    out = {}
    items = d.items() if isinstance(d, dict) else enumerate(d)
    for k, v in items:
        key = f'{prefix}{k}'
        if isinstance(v, (dict, list)) and not (isinstance(v, list) and v and not isinstance(v[0], (dict, list))):
            out.update(flat(v, key + '.'))
        else:
            out[key] = v
    return out


def assert_same_outputs(received, reference, rtol=1e-9):
    for topic in OUTPUTS:
        got = by_stamp(received[topic])
        assert sorted(got) == sorted(reference.outputs), topic
        for stamp, msg in got.items():
            want = flat(reference.outputs[stamp][topic])
            have = flat(msg)
            assert set(have) == set(want), (topic, set(have) ^ set(want))
            for key, w in want.items():
                h = have[key]
                if isinstance(w, float) or (isinstance(w, list) and w and isinstance(w[0], float)):
                    np.testing.assert_allclose(h, w, rtol=rtol, atol=1e-12, err_msg=f'{topic} {key} at {stamp}')
                elif key.endswith('frame_id'):
                    assert h == I.BASE_FRAME
                else:
                    assert h == w, (topic, key, stamp)


# -- the live run -------------------------------------------------------------------------------
def test_every_input_sample_processed(system, reference):
    N = reference.N
    assert system.procs['sim_node'].poll() == 0, system.procs['sim_node'].output()
    for topic in (*OUTPUTS, I.TOPIC_GROUND_TRUTH):
        stamps = [I.stamp_ns(m['header']) for m in system.received[topic]]
        assert stamps == [stamp_ns(k) for k in range(N)], topic       # all of them, in order, once
    d = system.diagnostics[-1].values
    assert int(d['samples_processed']) == N and int(d['samples_published']) == N
    assert int(d['samples_dropped']) == 0 and int(d['samples_incomplete']) == 0
    assert int(d['messages_late_dropped']) == 0 and int(d['sync_timeouts']) == 0
    assert int(d['measurements_nonfinite']) == 0 and int(d['resets']) == 0
    assert int(d['samples_wheels_disagree']) == 0          # no wheel locks or spins here


def test_no_nan_in_the_outputs(system):
    for topic in OUTPUTS:
        for msg in system.received[topic]:
            for key, v in flat(msg).items():
                values = v if isinstance(v, list) else [v]
                if isinstance(values[0] if values else None, float):
                    field = key.rsplit('.', 1)[-1]
                    if field in CONTRACT_NONFINITE:
                        continue
                    assert np.all(np.isfinite(values)), (topic, key)
    state = system.received[I.TOPIC_STATE][-1]
    assert math.isnan(state['pitch']) and math.isnan(state['heave'])       # not estimated (contract)
    assert len(state['covariance']) == len(state['state_names']) ** 2 == 49


def test_estimates_match_the_in_memory_pipeline(system, reference):
    """Same stamps, same inputs (float64 through CDR): the same numbers."""
    assert_same_outputs(system.received, reference)


def test_rms_against_ground_truth(system, reference):
    state = by_stamp(system.received[I.TOPIC_STATE])
    truth = by_stamp(system.received[I.TOPIC_GROUND_TRUTH])
    stamps = sorted(state)
    est = np.array([[state[s][f] for f in STATES] for s in stamps])
    tru = np.array([[truth[s][f] for f in STATES] for s in stamps])
    np.testing.assert_allclose(tru, reference.truth, rtol=0, atol=0)        # ground truth as simulated
    rms = dict(zip(STATES, np.sqrt(np.mean((est - tru) ** 2, axis=0))))
    ref_est = np.array([[reference.outputs[s][I.TOPIC_STATE][f] for f in STATES] for s in stamps])
    ref_rms = dict(zip(STATES, np.sqrt(np.mean((ref_est - reference.truth) ** 2, axis=0))))
    # the in-memory pipeline's errors (u 0.055, v 0.022, p 0.034, r 0.015, roll 0.0047, sideslip
    # 0.0013 with the shipped configuration) are the bound, with 1 % slack
    for f in STATES:
        assert rms[f] <= 1.01 * ref_rms[f] + 1e-12, (f, rms[f], ref_rms[f])
    # and sanity bounds that a broken pipeline (wrong axes, units, sensor order) would exceed
    bounds = {'u': 0.2, 'v': 0.1, 'p': 0.1, 'r': 0.05, 'roll': 0.02, 'sideslip': 0.01}
    for f, b in bounds.items():
        assert rms[f] < b, (f, rms[f])


def test_parameters_move_from_their_start_values(system, reference):
    first = system.received[I.TOPIC_PARAMETERS][0]
    last = system.received[I.TOPIC_PARAMETERS][-1]
    assert last['adapting'] is True
    true = reference.sim.params.observer_equivalent()
    for i, a in enumerate(reference.cfg.adapted):
        p0, p = first['parameters'][i], last['parameters'][i]
        assert p['name'] == a.name and (p['lower'], p['upper']) == (a.lower, a.upper)
        assert abs(p0['value'] - a.initial) < 0.5 * a.std                # one step from the start
        assert abs(p['value'] - a.initial) > 0.2, (a.name, p['value'], a.initial)
        assert abs(p['value'] - true[a.name]) < 3 * p['std'], (a.name, p['value'], p['std'], true[a.name])
    # b is learned (its uncertainty shrinks); h is weakly observable here and its random walk
    # outgrows the information (docs/reproduction.md), so only b's std is held to shrink
    b = next(p for p in last['parameters'] if p['name'] == 'b')
    assert b['std'] < 0.9 * next(a.std for a in reference.cfg.adapted if a.name == 'b')


def test_diagnostics(system, reference):
    diags = system.diagnostics
    assert diags, 'no /diagnostics from ekf_node'
    during = [d for d in diags if 0 < int(d.values['samples_processed']) < reference.N]
    assert during and all(d.level == 0 and d.message == 'running' for d in during), \
        [(d.level, d.message) for d in during]
    for key in ('update_rate_hz', 'samples_processed', 'samples_dropped', 'measurements_rejected',
                'measurements_nonfinite', 'resets', 'last_reset_reason', 'sensor_timeouts', 'adapting'):
        assert key in diags[-1].values, key
    # stamped with the node's clock: /clock time (use_sim_time), not wall time
    assert any(START <= d.stamp <= START + 11 for d in diags), [d.stamp for d in diags]
    rate = max(float(d.values['update_rate_hz']) for d in during)
    assert rate > 50, rate                                               # 5x real time: ~250 Hz


# -- recorder and player ------------------------------------------------------------------------
@pytest.fixture(scope='module')
def recorded_bag(system):
    rec = system.procs['recorder']
    rc = rec.stop(signal.SIGTERM)
    return SimpleNamespace(path=system.bag, rc=rc, log=rec.output())


def test_recorder_writes_every_input_sample(recorded_bag, reference):
    from rclpy.serialization import deserialize_message
    from rosbags.rosbag2 import Reader

    from vehicle_estimator.nodes.messages import message_class, to_dict

    assert recorded_bag.rc == 0, recorded_bag.log
    assert 'Traceback' not in recorded_bag.log
    meta = yaml.safe_load((recorded_bag.path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 8 and meta['storage_identifier'] == 'mcap'
    assert [f.suffix for f in recorded_bag.path.iterdir() if f.name != 'metadata.yaml'] == ['.mcap']
    with Reader(recorded_bag.path) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts == {t: reference.N for t in (*I.INPUT_TOPICS, I.TOPIC_GROUND_TRUTH)}
        conn = [c for c in reader.connections if c.topic == I.TOPIC_STEER]
        for i, (c, t, data) in enumerate(reader.messages(connections=conn)):
            msg = to_dict(deserialize_message(bytes(data), message_class(c.msgtype)))
            assert msg['angle'] == reference.inputs[stamp_ns(i)][I.TOPIC_STEER]['angle']


def test_player_replays_the_bag_into_the_ekf(system, recorded_bag, reference, ros_env):
    """After ~/reset, the recorded inputs played back give the live estimates again."""
    from std_srvs.srv import Trigger

    obs = system.obs
    ekf = system.procs['ekf_node']
    client = obs.node.create_client(Trigger, '/ekf_node/reset')
    assert client.wait_for_service(timeout_sec=TIMEOUT)
    future = client.call_async(Trigger.Request())
    obs.spin_until(future.done, 'calling ~/reset', [ekf])
    assert future.result().success
    obs.clear()
    player = NodeProcess('player', ros_env, args=[str(recorded_bag.path), '--rate', '1', '--wait-subscribers', '1',
                                                  '--depth', '1000', '--topics', *I.INPUT_TOPICS],
                         log=system.logs / 'player.log')
    try:
        obs.spin_until(lambda: player.poll() is not None, 'playing the bag', [ekf, player])
        assert player.poll() == 0, player.output()
        obs.spin_until(lambda: len(obs.received[I.TOPIC_STATE]) >= reference.N, 'waiting for the estimates', [ekf],
                       timeout=10)
    finally:
        player.stop()
    assert f'played {5 * reference.N} messages' in player.output()
    assert_same_outputs(obs.received, reference)


# -- services -----------------------------------------------------------------------------------
def test_services_reset_and_set_adaptation(system, reference, rclpy_context):
    from estimator_msgs.srv import SetAdaptation
    from std_srvs.srv import Trigger

    from vehicle_estimator.nodes.messages import make, message_class
    from vehicle_estimator.nodes.ros import reliable_qos

    obs = system.obs
    ekf = system.procs['ekf_node']

    def call(srv, name, request):
        client = obs.node.create_client(srv, name)
        assert client.wait_for_service(timeout_sec=TIMEOUT), name
        future = client.call_async(request)
        obs.spin_until(future.done, f'calling {name}', [ekf])
        return future.result()

    res = call(SetAdaptation, '/ekf_node/set_adaptation', SetAdaptation.Request(enable=False))
    assert res.success and res.message == 'adaptation disabled'
    res = call(Trigger, '/ekf_node/reset', Trigger.Request())
    assert res.success
    obs.clear()
    pubs = {t: obs.node.create_publisher(message_class(I.MESSAGE_TYPES[t]), t, reliable_qos(100))
            for t in I.INPUT_TOPICS}
    obs.spin_until(lambda: all(p.get_subscription_count() >= 1 for p in pubs.values()), 'matching', [ekf])
    K = 10
    for k in range(K):
        for t, data in reference.inputs[stamp_ns(k)].items():
            if t in pubs:
                pubs[t].publish(make(I.MESSAGE_TYPES[t], data))
    obs.spin_until(lambda: len(obs.received[I.TOPIC_PARAMETERS]) >= K, 'waiting for estimates', [ekf], timeout=10)
    for msg in obs.received[I.TOPIC_PARAMETERS]:
        assert msg['adapting'] is False
        for p, a in zip(msg['parameters'], reference.cfg.adapted):
            assert p['value'] == pytest.approx(a.initial, abs=1e-12), p           # held at the reset value
    res = call(SetAdaptation, '/ekf_node/set_adaptation', SetAdaptation.Request(enable=True))
    assert res.success and res.message == 'adaptation enabled'
    n = len(obs.diagnostics)
    obs.spin_until(lambda: len(obs.diagnostics) > n, 'waiting for diagnostics', [ekf], timeout=10)
    d = obs.diagnostics[-1].values
    assert d['adapting'] == 'True' and int(d['resets']) == 2 and d['last_reset_reason'] == 'service request'


# -- shutdown -----------------------------------------------------------------------------------
def test_ekf_node_stops_cleanly_on_sigterm(system):
    ekf = system.procs['ekf_node']
    assert ekf.poll() is None
    rc = ekf.stop(signal.SIGTERM, timeout=10)
    out = ekf.output()
    assert rc == 0, out
    assert 'Traceback' not in out and 'stopped:' in out


def test_sim_node_stops_cleanly_on_sigint_mid_run(system, ros_env):
    obs = system.obs
    obs.clear()
    sim = NodeProcess('sim_node', ros_env, sim_args('-p', 'wait_for_subscribers:=false'),
                      log=system.logs / 'sim_node_sigint.log', cwd=ROOT)
    try:
        obs.spin_until(lambda: len(obs.received[I.TOPIC_GROUND_TRUTH]) >= 5, 'waiting for sim_node', [sim])
    finally:
        rc = sim.stop(signal.SIGINT, timeout=10)
    out = sim.output()
    assert rc == 0, out
    assert 'Traceback' not in out and 'stopped at sample' in out


def test_ekf_node_rejects_an_unknown_parameter(ros_env):
    proc = NodeProcess('ekf_node', ros_env, ['--params-file', str(EKF_PARAMS), '-p', 'sync_timout:=0.2'],
                       cwd=ROOT)
    assert proc.wait(timeout=TIMEOUT) == 2
    out = proc.output()
    assert 'unknown parameter(s) sync_timout' in out and 'sync_timeout' in out, out
