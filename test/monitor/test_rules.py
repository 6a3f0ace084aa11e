"""The settled / settling / not-excited rule (vehicle_estimator.monitor.rules) on recorded
parameter histories: converging, drifting, noisy-but-settled and unexcited (test/monitor/histories.py),
evaluated along the history every 0.5 s exactly as the live monitor does."""
import math
from collections import Counter

import numpy as np
import pytest

from vehicle_estimator.monitor import settings as ms
from vehicle_estimator.monitor.rules import (NOT_EXCITED, SETTLED, SETTLING, Excitation, RuleSettings, excitation,
                                             judge, verdict_history)

from . import histories as H


def _run(history, **kw):
    t, value, std, inputs = history
    hist = verdict_history(t, value, std, inputs=inputs, **kw)
    times = np.array([h[0] for h in hist])
    return times, [h[1] for h in hist]


def test_converging_history_settles_once_converged():
    times, verdicts = _run(H.converging())
    status = [v.status for v in verdicts]
    early = [s for t, s in zip(times, status) if t < 8.0]
    assert set(early) == {SETTLING}, 'settled while still converging'
    first = times[status.index(SETTLED)]
    assert 10.0 < first < 30.0, first
    late = Counter(s for t, s in zip(times, status) if t >= 30.0)
    assert late[SETTLED] >= 0.95 * sum(late.values()), late
    assert status[-1] == SETTLED
    # while converging it is the drift that holds it back (sigma is already below 15 % at t = 8 s)
    at10 = verdicts[int(np.argmin(abs(times - 10.0)))]
    assert at10.status == SETTLING and 'drift' in at10.reason, at10


def test_drifting_history_never_settles():
    times, verdicts = _run(H.drifting())
    after = [v for t, v in zip(times, verdicts) if t >= 5.0]
    assert all(v.status == SETTLING for v in after), Counter(v.status for v in after)
    # the reason is the drift, not the uncertainty (sigma is 2 % of the value)
    assert all('drift' in v.reason and 'rsd' not in v.reason for v in after if v.samples >= 10 and v.span >= 5)
    last = verdicts[-1]
    assert last.drift == pytest.approx(0.006 * 10.0, rel=0.25)  # the trend: 0.006 per s over a 10-s window
    assert last.rsd < 0.05


def test_noisy_but_settled_history_is_settled():
    times, verdicts = _run(H.noisy_settled())
    status = [v.status for t, v in zip(times, verdicts) if t >= 10.0]
    counts = Counter(status)
    assert counts[SETTLED] >= 0.95 * len(status), counts
    assert verdicts[-1].status == SETTLED
    # the trend the jitter leaves in a window is often beyond the 1 % relative floor: it passes
    # because it stays within the estimate's own sigma
    assert np.nanmax([v.drift for v in verdicts]) > 0.01 * 1.1


def test_unexcited_history_is_not_excited_even_though_flat_and_certain():
    times, verdicts = _run(H.unexcited())
    status = [v.status for t, v in zip(times, verdicts) if t >= 5.0]
    assert set(status) == {NOT_EXCITED}, Counter(status)
    # flat with a small sigma: without the excitation test it would be called settled
    t, value, std, _ = H.unexcited()
    assert verdict_history(t, value, std, inputs=None)[-1][1].status == SETTLED
    assert 'RMS a_y' in verdicts[-1].reason and 'RMS steer' in verdicts[-1].reason


def test_excitation_returning_lets_a_parameter_settle():
    t, value, std, straight = H.unexcited(40.0)
    _, _, _, excited = H.converging(40.0)
    half = t < 20.0
    inputs = {k: (t, np.where(half, straight[k][1], excited[k][1])) for k in ('lateral', 'steer', 'speed')}
    hist = verdict_history(t, value, std, inputs=inputs)
    at = {round(ti * 2) / 2: v.status for ti, v in hist}
    assert at[15.0] == NOT_EXCITED
    assert at[19.5] == NOT_EXCITED
    assert at[39.5] == SETTLED


def test_collecting_at_start_and_empty():
    assert judge([], [], [], None).status == SETTLING
    t = np.arange(0, 2.0, 0.02)
    v = judge(t, np.ones_like(t), np.full_like(t, 0.01), None)
    assert v.status == SETTLING and v.reason.startswith('collecting')


def test_hysteresis_keeps_a_settled_verdict_on_the_edge():
    t = np.arange(0, 10.0, 0.02)
    s = RuleSettings()
    value = np.ones_like(t)
    std = np.full_like(t, 0.16)      # rsd 16 %: above 15 %, below 15 % * 1.25
    assert judge(t, value, std, None, s).status == SETTLING
    assert judge(t, value, std, None, s, previous=SETTLED).status == SETTLED
    std2 = np.full_like(t, 0.19)     # beyond the hysteresis band
    assert judge(t, value, std2, None, s, previous=SETTLED).status == SETTLING


def test_excitation_index_and_speed_gate():
    s = RuleSettings()
    assert Excitation(lateral_rms=1.0).index(s) == pytest.approx(2.0)
    assert Excitation(steer_rms=math.radians(0.5)).index(s) == pytest.approx(math.radians(0.5) / 0.0044)
    assert Excitation(lateral_rms=3.0, speed_mean=1.0).index(s) == 0.0          # standing still
    assert math.isnan(Excitation().index(s))                                    # nothing measured: unknown
    lon = RuleSettings(excitation='longitudinal')
    assert Excitation(lateral_rms=3.0, longitudinal_std=0.1).index(lon) == pytest.approx(0.1 / 0.3)
    assert Excitation(lateral_rms=3.0, longitudinal_std=0.1).index(RuleSettings(excitation='any')) == pytest.approx(6.0)
    assert Excitation().index(RuleSettings(excitation='none')) == math.inf
    # RMS about zero: a steady turn is excitation; the window is respected
    t = np.arange(0, 20.0, 0.02)
    ay = np.where(t < 10.0, 0.0, 2.0)
    e = excitation(20.0, 10.0, lateral=(t, ay))
    assert e.lateral_rms == pytest.approx(2.0, rel=0.01)
    assert excitation(9.9, 5.0, lateral=(t, ay)).lateral_rms == 0.0


def test_rule_settings_are_validated():
    with pytest.raises(ValueError, match='rsd_max'):
        RuleSettings(rsd_max=0)
    with pytest.raises(ValueError, match='excitation'):
        RuleSettings(excitation='sideways')
    with pytest.raises(ValueError, match='hysteresis'):
        RuleSettings(hysteresis=0.5)


def test_monitor_yaml_loads_and_errors_name_the_key(tmp_path):
    repo = ms.default_config_path()
    assert repo is not None and repo.name == 'monitor.yaml'
    s = ms.load(repo)
    assert s.dashboard.host == '127.0.0.1'
    assert s.rule_for('m').excitation in ('any', 'longitudinal')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('rule: {rsd_maximum: 0.1}\n')
    with pytest.raises(ms.MonitorConfigError, match="rule: unknown key.*'rsd_maximum'.*valid keys: window"):
        ms.load(bad)
    bad.write_text('parameters: {b: {drift_max: -1}}\n')
    with pytest.raises(ms.MonitorConfigError, match='parameters.b: drift_max must be a positive number'):
        ms.load(bad)
    bad.write_text('dashboard: {port: 70000}\n')
    with pytest.raises(ms.MonitorConfigError, match='dashboard.port'):
        ms.load(bad)
