"""The long live run (marker ``slow``): sim_node + ekf_node at 50 Hz for NODE_SOAK_S seconds (1800).

    NODE_SOAK_S=150 .venv/bin/python -m pytest -m slow test/nodes/test_soak.py -s

Runs ``benchmarks/node_bench.py`` (its own free ROS domain, loopback only, default node settings:
best-effort inputs at real time) and checks its numbers:

* **accounting**: every sample the simulator published is processed, held (no input) or counted
  by the node as missed (stamp gaps); the only others are those lost before the first or after the
  last estimate, which the node cannot see (at most a second's worth);
* **memory flat**: ekf_node's RSS grows by less than RSS_GROWTH_MB between minute 5 (for runs under
  15 min: a third into the run) and the end. Everything the node holds per sample is bounded (the
  synchroniser's 50 pending and 50 remembered samples, 500 timings, a fixed latency histogram), so
  what may move is the allocator (arenas, a few MB at most); a leak of one small object per sample
  (~100 bytes) grows by 7.5 MB over the 25 minutes, which this bound catches;
* **no unbounded lag**: in every RSS interval (60 s) the median from a sample's stamp to its
  estimate here stays below 20 ms and the 99th percentile below 200 ms (a node falling behind at
  50 Hz would lag by its queues: 200 messages = 4 s), and at most 10 samples are ever pending.

Timings (latency, CPU) are printed, not asserted: they are the benchmark's business.
"""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]
DURATION = float(os.environ.get('NODE_SOAK_S', '1800'))
RSS_GROWTH_MB = 5.0
LEAD_LOST_MAX = 50                 # samples (1 s) the transport may lose before the first estimate


@pytest.fixture(scope='module')
def soak(ros_env, tmp_path_factory):
    out = tmp_path_factory.mktemp('soak')
    every = 60.0 if DURATION >= 600 else max(DURATION / 10, 5.0)
    cmd = [sys.executable, str(ROOT / 'benchmarks' / 'node_bench.py'), '--duration', str(DURATION),
           '--sample-every', str(every), '--json', str(out / 'soak.json'), '--logs', str(out / 'logs')]
    proc = subprocess.run(cmd, env=ros_env, cwd=ROOT, capture_output=True, text=True, timeout=DURATION + 600)
    print(proc.stdout[-6000:])
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return json.loads((out / 'soak.json').read_text())['runs'][0]


def test_every_sample_processed_or_counted(soak):
    r = soak
    assert r['ekf_exit'] == 0
    seen = r['samples_published'] - r['samples_lost_before_first_estimate'] - r['samples_lost_after_last_estimate']
    counted = r['samples_processed'] + r['samples_held_no_input'] + r['samples_missed_stamp_gaps']
    print({k: r[k] for k in ('samples_published', 'samples_processed', 'samples_held_no_input', 'samples_dropped',
                             'samples_missed_stamp_gaps', 'samples_incomplete', 'samples_lost_before_first_estimate',
                             'samples_lost_after_last_estimate', 'estimates_received', 'resets')})
    assert counted == seen, r
    assert r['estimates_received'] == r['samples_processed']
    assert r['samples_lost_before_first_estimate'] <= LEAD_LOST_MAX and r['samples_lost_after_last_estimate'] <= LEAD_LOST_MAX
    assert r['resets'] == 0
    assert r['samples_published'] >= DURATION / 0.02


def test_memory_flat(soak):
    series = soak['rss_mb']
    start = 300.0 if DURATION >= 900 else DURATION / 3
    base = next(s for s in series if s['t'] >= start)
    end = series[-1]
    print('ekf_node RSS (t s, MB):', [(s['t'], s['rss_mb']) for s in series])
    assert end['t'] >= DURATION - 5
    assert end['rss_mb'] - base['rss_mb'] < RSS_GROWTH_MB, (base, end)


def test_no_unbounded_lag(soak):
    intervals = [s for s in soak['rss_mb'] if 'e2e_ms_p50' in s]
    print('stamp -> estimate per interval (t s, p50 ms, p99 ms):',
          [(s['t'], s['e2e_ms_p50'], s['e2e_ms_p99']) for s in intervals])
    print('latency in ekf_node (ms):', soak['latency_ms'], '; ekf_node CPU %:', soak['ekf_cpu_percent'])
    assert len(intervals) >= 5
    for s in intervals:
        assert s['e2e_ms_p50'] < 20 and s['e2e_ms_p99'] < 200, s
    assert soak['sync_pending_max'] <= 10
