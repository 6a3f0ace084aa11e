"""Low speed, standstill, reversing and steer at the mechanical limit through a live ekf_node.

The shipped scenarios all run at 18-20 m/s, so the runs here come from the source simulator's
constant-input scenarios (``vehicle_source_sim.scenarios.constant_scenario``, physically
consistent sensors with their noise), published by this process through
``interface.sim_sample_messages`` at 5x real time (reliable inputs) into ``ekf_node`` (its own
process, default ``config/estimator.yaml``: h and b adapted). STEER_LIMIT = 0.6 rad (34 deg) is
taken as the mechanical limit of the front road wheels (a passenger car's inner wheel reaches
35-40 deg). Each segment restarts the stamps (a backwards time jump: the node resets the filter,
keeping the learned parameters), so every segment also starts from a reset in that condition.

Asserted: every number of every published estimate message is finite (NaN only where the
contract has it: pitch and heave; inf only for an ungated channel's gate), every sample is
estimated, the estimated forward speed has the sign of the true one while reversing and is the
reference point's at full lock,
/diagnostics never reports an ERROR or a non-finite estimate, no divergence reset happens
(resets = the segments' time jumps), no reading is taken as out of range, and the numbers it
reports are finite.
"""
import math
import signal
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from vehicle_estimator import interface as I
from vehicle_estimator.nodes.launch import NodeProcess

from .test_nodes_live import OUTPUTS, Observer, distinct_reports, flat

pytestmark = [pytest.mark.ros, pytest.mark.filterwarnings('ignore::DeprecationWarning:lark')]

ROOT = Path(__file__).resolve().parents[2]
EKF_PARAMS = ROOT / 'config' / 'ekf_node.yaml'
T, START, SPEEDUP = 0.02, 1000.0, 5.0
STEER_LIMIT = 0.6                  # rad, front road-wheel angle at full lock
#: name, duration (s), initial speed (m/s), constant inputs (steer rad; drive torque N m, default: cruise)
SEGMENTS = [
    ('full lock at 5 m/s', 4.0, 5.0, dict(steer=STEER_LIMIT)),
    ('braking through standstill into reverse, opposite lock', 6.0, 3.0, dict(steer=-STEER_LIMIT, drive_torque=-150.0)),
    ('standstill, steering at full lock', 3.0, 0.0, dict(steer=STEER_LIMIT, drive_torque=0.0)),
    ('reversing at full lock', 4.0, -3.0, dict(steer=-STEER_LIMIT, drive_torque=0.0)),
]
#: fields that may be non-finite by the contract (docs/development.md, "Interfaces")
MAY_BE_NAN = ('pitch', 'heave')
MAY_BE_INF = ('gate',)


def stamp_ns(k):
    return int(round(START * 1e9)) + int(round(k * T * 1e9))


@pytest.fixture(scope='module')
def segments():
    from vehicle_source_sim import default_config_path, load_config, simulate
    from vehicle_source_sim.scenarios import constant_scenario

    params, layout, noise = load_config(default_config_path())
    out = []
    for name, duration, speed, inputs in SEGMENTS:
        sim = simulate(constant_scenario(name, duration, speed, **inputs), seed=7, T=T, params=params,
                       sensors=layout, noise=noise)
        out.append(SimpleNamespace(name=name, sim=sim, N=sim.N))
    # the conditions are really there
    u = {s.name: s.sim.truth['u'] for s in out}
    assert np.min(u[SEGMENTS[1][0]]) < -0.3 < 0.3 < np.max(u[SEGMENTS[1][0]])        # through zero
    assert np.max(np.abs(u[SEGMENTS[2][0]])) < 0.02           # standing (steering at rest: a few mm/s of creep)
    assert np.max(u[SEGMENTS[3][0]]) < -0.5                   # reversing all along (-3 m/s, slowing at lock)
    assert abs(out[0].sim.sensors['steer'][-1] - STEER_LIMIT) < 1e-9
    return out


@pytest.fixture(scope='module')
def run(ros_env, rclpy_context, segments, tmp_path_factory):
    from vehicle_estimator.nodes.messages import fill, message_class
    from vehicle_estimator.nodes.ros import reliable_qos

    logs = tmp_path_factory.mktemp('logs')
    obs = Observer(rclpy_context)
    ekf = NodeProcess('ekf_node', ros_env, ['--params-file', str(EKF_PARAMS), '-p', 'input_reliability:=reliable',
                                            '-p', 'sync_timeout:=0.5', '-p', 'topic_timeout:=2.0',
                                            '-p', 'diagnostics_period:=0.2'], log=logs / 'ekf_node.log', cwd=ROOT)
    node = obs.node
    classes = {t: message_class(I.MESSAGE_TYPES[t]) for t in I.INPUT_TOPICS}
    pubs = {t: node.create_publisher(classes[t], t, reliable_qos(1000)) for t in I.INPUT_TOPICS}
    t0 = time.monotonic()
    try:
        obs.spin_until(lambda: all(obs.subs[t].get_publisher_count() > 0 for t in OUTPUTS)
                       and all(p.get_subscription_count() > 0 for p in pubs.values()), 'matching', [ekf])
        bounds = []                 # index range of each segment's estimates
        for seg in segments:
            first = len(obs.received[I.TOPIC_STATE])
            next_t = time.monotonic()
            for k in range(seg.N):
                for t, data in I.sim_sample_messages(seg.sim, k, stamp_ns(k)).items():
                    if t in pubs:
                        pubs[t].publish(fill(classes[t](), data))
                next_t += T / SPEEDUP
                obs.spin_until(lambda: time.monotonic() >= next_t, f'publishing {seg.name}', [ekf])
            obs.spin_until(lambda: len(obs.received[I.TOPIC_STATE]) >= first + seg.N, f'estimates of {seg.name}',
                           [ekf], timeout=15)
            bounds.append((first, first + seg.N))
        n_diag = len(obs.diagnostics)
        obs.spin_until(lambda: len(obs.diagnostics) > n_diag + 1, 'the last diagnostics', [ekf], timeout=10)
        alive = ekf.poll() is None
        rc = ekf.stop(signal.SIGTERM)
        yield SimpleNamespace(received={t: list(v) for t, v in obs.received.items()}, diags=list(obs.diagnostics),
                              bounds=bounds, alive=alive, rc=rc, log=ekf.output(), wall=time.monotonic() - t0)
    finally:
        ekf.stop(signal.SIGTERM)
        obs.close()


def test_every_sample_estimated_and_the_node_survives(run, segments):
    print(f'wall time of the run: {run.wall:.1f} s')
    assert run.alive and run.rc == 0, run.log[-3000:]
    assert 'Traceback' not in run.log
    for topic in OUTPUTS:
        assert len(run.received[topic]) == sum(s.N for s in segments), topic
    for (a, b), seg in zip(run.bounds, segments):
        assert [I.stamp_ns(m['header']) for m in run.received[I.TOPIC_STATE][a:b]] == [stamp_ns(k) for k in range(seg.N)]


def test_no_nan_or_inf_in_any_published_estimate(run):
    bad = []
    for topic in OUTPUTS:
        for msg in run.received[topic]:
            for key, value in flat(msg).items():
                values = value if isinstance(value, list) else [value]
                for v in values:
                    if not isinstance(v, float) or math.isfinite(v):
                        continue
                    leaf = key.rsplit('.', 1)[-1]
                    if (math.isnan(v) and leaf in MAY_BE_NAN) or (math.isinf(v) and leaf in MAY_BE_INF):
                        continue
                    bad.append((topic, I.stamp_ns(msg['header']), key, v))
    assert not bad, bad[:20]
    # the covariance that goes out is a covariance: symmetric, non-negative diagonal
    for msg in run.received[I.TOPIC_STATE]:
        n = len(msg['state_names'])
        P = np.array(msg['covariance']).reshape(n, n)
        assert np.allclose(P, P.T, rtol=1e-9, atol=1e-12) and np.all(np.diag(P) >= 0), I.stamp_ns(msg['header'])


def test_reversing_is_estimated_as_reversing(run, segments):
    for (a, b), seg in zip(run.bounds, segments):
        u_true = seg.sim.truth['u']
        u_est = np.array([m['u'] for m in run.received[I.TOPIC_STATE][a:b]])
        moving = np.abs(u_true) > 0.5
        moving[:25] = False                       # the first half second after the reset
        wrong = np.flatnonzero(moving & (np.sign(u_est) != np.sign(u_true)))
        print(f'{seg.name}: u true {u_true[-1]:+.2f}, estimated {u_est[-1]:+.2f} m/s at the end; '
              f'max |error| {np.max(np.abs(u_est - u_true)[25:]):.2f} m/s')
        assert not len(wrong), (seg.name, wrong[:10], u_est[wrong[:10]], u_true[wrong[:10]])


def test_full_lock_speed_is_the_reference_point_s(run, segments):
    """At full lock the front wheels roll on wider circles than the reference point; their
    speed counts in their wheel plane (observer_model.md, (8)), so u is the reference point's:
    within 10 % over the segment's last second (with u cos alpha for the wheels' ground speed
    it came out 17 % high)."""
    (a, b), seg = run.bounds[0], segments[0]
    u_true = seg.sim.truth['u'][-50:]
    u_est = np.array([m['u'] for m in run.received[I.TOPIC_STATE][a:b]])[-50:]
    err = np.mean(u_est - u_true) / np.mean(u_true)
    print(f'{seg.name}: u {np.mean(u_est):.3f} m/s, true {np.mean(u_true):.3f} ({err:+.1%})')
    assert abs(err) < 0.1


def test_diagnostics_stay_sane(run, segments):
    seen = distinct_reports(run.diags)
    assert all(x.level < 2 for x in run.diags), seen
    assert not any('non-finite' in x.message for x in run.diags), seen
    allowed = ('running', 'waiting for inputs', 'filter reset: time jump back')
    assert all(m.startswith(allowed) for _, m in seen), seen
    d = run.diags[-1].values
    print({k: d[k] for k in ('samples_processed', 'resets', 'time_jumps', 'measurements_rejected',
                             'measurements_out_of_range', 'step_time_ms_max', 'parameter h', 'parameter b')})
    assert int(d['samples_processed']) == sum(s.N for s in segments)
    assert int(d['time_jumps']) == len(segments) - 1
    assert int(d['resets']) == int(d['time_jumps']), d['last_reset_reason']       # no divergence reset
    assert int(d['measurements_out_of_range']) == 0 and int(d['measurements_nonfinite']) == 0
    assert int(d['samples_dropped']) == 0 and int(d['samples_held_no_input']) == 0
    for key in ('step_time_ms_mean', 'step_time_ms_max', 'processing_ms_mean', 'processing_ms_max'):
        assert math.isfinite(float(d[key])) and float(d[key]) > 0, (key, d[key])
    for name in ('h', 'b'):
        value, std = (float(x) for x in d[f'parameter {name}'].split('+-'))
        assert math.isfinite(value) and math.isfinite(std) and std >= 0, (name, d[f'parameter {name}'])
