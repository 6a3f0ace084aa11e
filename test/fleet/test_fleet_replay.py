"""fleet replay on a local cluster of 2 workers: 20 logs of 3 vehicles, one truncated and one with
a NaN steering channel; the dataset, the two bad logs' errors, the per-step rows against the
single-log replays, a rerun that does no work."""
from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
import pytest

from vehicle_estimator import bags
from vehicle_estimator.fleet import dataset as dsl
from vehicle_estimator.fleet import load_manifest, read_table, replay_fleet

from .conftest import N_LOGS, NAN_STEER, TRUNCATED, VEHICLES


@pytest.fixture(scope='module')
def run(fleet_logs, scheduler, tmp_path_factory):
    out = tmp_path_factory.mktemp('fleet') / 'out'
    said: list[str] = []
    specs = load_manifest([], str(fleet_logs / 'fleet.csv'))
    return specs, replay_fleet(specs, out, scheduler=scheduler, progress=said.append), said


def test_every_log_has_a_summary_row_and_the_bad_ones_their_errors(run):
    specs, res, said = run
    summary = {(r['vehicle'], r['log']): r for r in dsl.summary_rows(read_table(res.out, dsl.SUMMARY))}
    assert len(summary) == N_LOGS and {v for v, _ in summary} == set(VEHICLES)
    bad = {r['log']: r for r in res.bad}
    assert set(bad) == {TRUNCATED, NAN_STEER}
    assert bad[TRUNCATED]['verdict'] == 'damaged' and 'cut off' in bad[TRUNCATED]['error']
    assert bad[TRUNCATED]['steps'] > 0                           # replayed up to the cut
    assert bad[NAN_STEER]['verdict'] == 'failed' and 'no step had fresh inputs' in bad[NAN_STEER]['error']
    for key, r in summary.items():
        if r['log'] in bad:
            continue
        assert r['verdict'] in ('ok', 'degraded') and r['error'] is None, key
        assert r['steps'] == round(r['duration_s'] / 0.02) and r['mean_nis'] > 0
        assert set(r['parameters']) == set(r['parameters_std']) == {'h', 'b'}
        assert r['rms']['u'] >= 0
    assert said[-1].startswith(f'fleet: {N_LOGS}/{N_LOGS} logs ({N_LOGS - 1} done, 0 skipped, 1 failed)')


def test_per_step_rows_are_the_single_log_replays(run, tmp_path):
    """Same code on the same machine: the same numbers (rtol 1e-12 leaves room for nothing but a
    changed computation); integers and flags exactly."""
    specs, res, _ = run
    steps = read_table(res.out, dsl.STEPS)
    assert set(zip(steps['vehicle'].to_pylist(), steps['log'].to_pylist())) == {
        (s.vehicle, s.log) for s in specs if s.log != NAN_STEER}
    for s in specs:
        if s.log == NAN_STEER:
            continue
        single = bags.replay(s.path, s.config, tmp_path / s.log, csv=False, parquet=True, plots=False)
        ref = pq.read_table(single.paths['parquet'])
        got = pq.read_table(dsl.log_dir(res.out, dsl.STEPS, s.vehicle, s.log) / dsl.PART)
        assert got.schema == ref.schema and got.num_rows == ref.num_rows == single.steps
        for name in ref.column_names:
            a, b = got[name].to_numpy(), ref[name].to_numpy()
            if a.dtype.kind == 'f':
                np.testing.assert_allclose(a, b, rtol=1e-12, atol=0, err_msg=f'{s.log} {name}')
            else:
                assert (a == b).all(), (s.log, name)


def test_parameter_histories_follow_the_logs_of_each_vehicle(run):
    specs, res, _ = run
    hist = read_table(res.out, dsl.PARAMETERS).to_pylist()
    for vehicle in VEHICLES:
        good = [s.log for s in specs if s.vehicle == vehicle and s.log != NAN_STEER]
        mine = [h for h in hist if h['vehicle'] == vehicle]
        assert [h['log'] for h in mine if h['parameter'] == 'h'] == good        # by start time
        assert all(h['std'] > 0 and np.isfinite(h['value']) for h in mine)


def test_the_report_lists_the_worst_logs_first(run):
    _, res, _ = run
    assert res.paths['png'].stat().st_size > 10_000
    text = res.paths['html'].read_text()
    rows = text.split('<tr>')[2:]
    assert NAN_STEER in rows[0] and TRUNCATED in rows[1], rows[:2]


def test_a_rerun_does_no_work(run, scheduler):
    specs, res, _ = run
    files = sorted((res.out / dsl.STEPS).rglob('*.parquet')) + sorted((res.out / dsl.SUMMARY).rglob('*.parquet'))
    before = {f: f.stat().st_mtime_ns for f in files}
    said: list[str] = []
    again = replay_fleet(specs, res.out, scheduler=scheduler, progress=said.append, report=False)
    assert said[-1].startswith(f'fleet: {N_LOGS}/{N_LOGS} logs (0 done, {N_LOGS} skipped, 0 failed)')
    assert {f: f.stat().st_mtime_ns for f in files} == before
    assert again.rows == res.rows
