"""Offline replay speed and memory: 50 Hz simulator bags (generated on the fly) through
`vehicle-estimator replay`, stage by stage, with the peak memory of the replay process.

    .venv/bin/python benchmarks/replay_bench.py [--minutes 10 60] [--keep DIR] [--outputs bag,csv,all]
                                                [--bag BAG] [--no-peer]

Each bag length is replayed once per output set (each replay in a fresh process, so that its
peak RSS is its own and it pays its own start-up: numba's cached kernels, matplotlib):

* ``bag``: the estimates bag only (``--no-csv --no-plots``): every input topic read and decoded,
  ground truth included, the four output topics encoded and written -- the issue's target;
* ``csv``: plus ``estimates.csv``;
* ``all``: plus the PNG plots (what ``vehicle-estimator replay`` does by default);
* ``smooth``: ``csv`` with ``--smooth`` (the RTS smoother's stage, its 10 s lag; issue 23):
  compare with ``csv`` for the smoother's cost and memory.

Stages (timed inside the replay, ``summary.yaml`` -> ``timing``): read (MCAP records of the mapped
topics, chunks decompressed), decode (header stamps and mapped fields, batch CDR), timeline (the
streamed timing rules), filter (``Estimator.run_block``; its first call loads numba's cached
kernels, about 0.3 s), build (output messages column-wise), encode + write (the output MCAP),
table (CSV columns, RMS sums, plotted rows), csv (formatting and writing), plots; "other" is the
rest of the replay call (configuration, opening the bag, set-up of decoders and encoders,
summary). End to end is the replay call's wall time (the imports before it are not counted,
they are reported separately).

Peak RSS is VmHWM of the replay process (/proc/self/status; ``ru_maxrss`` is printed too, but
on Linux it keeps the RSS of the parent at the fork, the benchmark's own, after execve), and
the RSS after the imports, before the replay. The peer row reads and decodes the same input bag
with rosbags alone (its Reader and ``deserialize_cdr``).
"""
from __future__ import annotations

import argparse
import json
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from machine import describe  # benchmarks/machine.py (run as a script from any folder)

ROOT = Path(__file__).resolve().parents[1]
#: (csv, plots, smoother) of each output set
OUTPUTS = {'bag': (False, False, False), 'csv': (True, False, False), 'all': (True, True, False),
           'smooth': (True, False, True)}


def rosbags_decode(bag: Path, topics: set[str]) -> tuple[float, int]:
    """Reading and decoding with rosbags only (the peer): seconds, messages."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    t0 = time.perf_counter()
    n = 0
    with Reader(bag) as r:
        store = get_typestore(Stores.EMPTY)
        types = {}
        for c in r.connections:
            types.update(get_types_from_msg(c.msgdef.data, c.msgtype))
        store.register(types)
        conns = [c for c in r.connections if c.topic in topics]
        for c, _t, raw in r.messages(connections=conns):
            store.deserialize_cdr(raw, c.msgtype)
            n += 1
    return time.perf_counter() - t0, n


def _status_mb(key: str) -> float:
    with open('/proc/self/status') as fh:
        for line in fh:
            if line.startswith(key + ':'):
                return int(line.split()[1]) / 1024
    return float('nan')


def run_child(bag: str, out: str, config: str, csv: bool, plots: bool, smooth: bool) -> int:
    t0 = time.perf_counter()
    from vehicle_estimator import bags
    t_import = time.perf_counter() - t0
    rss_imports = _status_mb('VmRSS')
    t0 = time.perf_counter()
    res = bags.replay(bag, config, out, csv=csv, plots=plots, keep_table=False, smooth=10.0 if smooth else None)
    wall = time.perf_counter() - t0
    print(json.dumps({'wall': wall, 'import_s': t_import, 'timing': res.summary['timing'], 'steps': res.steps,
                      'duration': res.summary['steps']['duration_s'],
                      'mapped_messages': sum(v['messages'] for v in res.summary['topics'].values()),
                      'topics': sorted(res.summary['topics']), 'error': str(res.read_error or ''),
                      'rss_imports_mb': rss_imports,
                      'maxrss_mb': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                      'vmhwm_mb': _status_mb('VmHWM')}))
    return 0


def make_bag(scenario: str, minutes: float, bag: Path) -> float:
    import vehicle_source_sim as vss
    from vehicle_estimator import bags
    t0 = time.perf_counter()
    sim = vss.simulate(scenario, seed=101, duration=minutes * 60.0)
    t1 = time.perf_counter()
    bags.write_sim_bag(sim, bag)
    t2 = time.perf_counter()
    info = bags.open_bag(bag)
    n_in = sum(t.count for t in info.topics.values())
    size = sum(f.stat().st_size for f in info.files)
    duration = float(sim.t[-1] + sim.T)
    print(f'bag: {scenario}, {duration:.0f} s at {1 / sim.T:.0f} Hz, {n_in} messages on {len(info.topics)} topics, '
          f'{size / 1e6:.1f} MB; simulated in {t1 - t0:.1f} s, written (sim-to-bag) in {t2 - t1:.2f} s')
    return duration


def report(child: dict, what: str) -> None:
    tm, steps, n_mapped, duration = child['timing'], child['steps'], child['mapped_messages'], child['duration']
    wall = child['wall']
    n_out = 4 * steps
    rows = [
        ('read (MCAP records)', tm['read_s'], n_mapped, 'msg'),
        ('decode (batch CDR)', tm['decode_s'], n_mapped, 'msg'),
        ('timeline (streamed rules)', tm.get('timeline_s', 0.0), steps, 'step'),
        ('filter (Estimator.run_block)', tm['filter_s'], steps, 'step'),
        ('smoother (--smooth)', tm.get('smooth_s', 0.0), steps, 'step'),
        ('build (output columns)', tm['build_messages_s'], n_out, 'msg'),
        ('encode + write output MCAP', tm['encode_write_s'], n_out, 'msg'),
        ('table (columns, RMS, plot rows)', tm.get('table_s', 0.0), steps, 'step'),
        ('csv', tm['csv_s'], steps, 'row'),
        ('plots', tm['plots_s'], steps, 'step'),
    ]
    other = wall - sum(r[1] for r in rows)
    print(f'\n[{what}] replay of {steps} steps, {duration:.0f} s of log ({n_mapped} input messages on the mapped '
          f'topics, {n_out} output messages):')
    print(f'  {"stage":34s} {"seconds":>8s} {"per second":>16s} {"x real time":>12s}')
    for name, sec, n, unit in rows:
        if sec <= 0:
            continue
        print(f'  {name:34s} {sec:8.3f} {n / sec:>11,.0f} {unit + "s":5s} {duration / sec:>11,.0f}')
    print(f'  {"other (set-up, summary)":34s} {other:8.3f}')
    print(f'  {"end to end":34s} {wall:8.3f} {"":>16s} {duration / wall:>12,.1f}')
    print(f'  filter: {tm["filter_s"] / steps * 1e6:.1f} us per step (first call included); imports before the '
          f'replay {child["import_s"]:.2f} s (not counted)')
    print(f'  peak RSS {child["vmhwm_mb"]:.0f} MB (VmHWM; ru_maxrss {child["maxrss_mb"]:.0f} MB); after the imports '
          f'{child["rss_imports_mb"]:.0f} MB')


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == '--child':
        return run_child(argv[1], argv[2], argv[3], '--no-csv' not in argv, '--no-plots' not in argv,
                         '--smooth' in argv)
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--minutes', type=float, nargs='+', default=[10.0], help='bag lengths (default: 10)')
    ap.add_argument('--scenario', default='cog_identification')
    ap.add_argument('--config', default=str(ROOT / 'config' / 'estimator.yaml'))
    ap.add_argument('--keep', default=None, help='keep the bags and outputs in this folder (and reuse its bags)')
    ap.add_argument('--outputs', default='bag,csv,all', help='output sets to time: bag, csv, all (default: all three)')
    ap.add_argument('--bag', default=None, help='replay this bag instead of simulating one')
    ap.add_argument('--no-peer', action='store_true', help='skip the rosbags comparison')
    args = ap.parse_args(argv)
    sets = [s.strip() for s in args.outputs.split(',') if s.strip()]
    bad = [s for s in sets if s not in OUTPUTS]
    if bad:
        ap.error(f'unknown output set(s) {", ".join(bad)}; choose from {", ".join(OUTPUTS)}')

    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix='replay_bench_'))
    work.mkdir(parents=True, exist_ok=True)
    print(f'machine: {describe()}')
    summary = []
    lengths = [None] if args.bag else args.minutes
    for minutes in lengths:
        if args.bag:
            bag = Path(args.bag)
            print(f'bag: {bag}')
        else:
            bag = work / f'bag_{minutes:g}min'
            if bag.exists() and args.keep:
                print(f'bag: {bag} (kept from an earlier run)')
            else:
                shutil.rmtree(bag, ignore_errors=True)
                make_bag(args.scenario, minutes, bag)
        child = None
        for what in sets:
            out = work / f'out_{bag.name}_{what}'
            shutil.rmtree(out, ignore_errors=True)
            csv, plots, smooth = OUTPUTS[what]
            cmd = [sys.executable, __file__, '--child', str(bag), str(out), args.config]
            cmd += [] if csv else ['--no-csv']
            cmd += [] if plots else ['--no-plots']
            cmd += ['--smooth'] if smooth else []
            child = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.splitlines()[-1])
            if child['error']:
                print(f'error: {child["error"]}')
                return 1
            report(child, f'{what}, {bag.name}')
            summary.append((bag.name, what, child['duration'] / child['wall'], child['vmhwm_mb']))
        if child is not None and not args.no_peer:
            secs, n = rosbags_decode(bag, set(child['topics']))
            ours = child['timing']['read_s'] + child['timing']['decode_s']
            print(f'\n  peer: rosbags Reader + deserialize_cdr of the same {n} messages: {secs:.3f} s = '
                  f'{n / secs:,.0f} msg/s ({secs / ours:.1f}x the time of read + decode here, '
                  f'{child["mapped_messages"] / ours:,.0f} msg/s)')
    print('\nsummary (end-to-end real-time factor, peak RSS of the replay process):')
    for name, what, rtf, rss in summary:
        print(f'  {name:14s} {what:6s} {rtf:8.1f}x  {rss:6.0f} MB')
    if not args.keep:
        shutil.rmtree(work)
    return 0


if __name__ == '__main__':
    sys.exit(main())
