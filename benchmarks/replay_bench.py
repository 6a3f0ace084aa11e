"""Offline replay speed: a 10-minute 50 Hz simulator bag (generated on the fly) through
`vehicle-estimator replay`, stage by stage.

    .venv/bin/python benchmarks/replay_bench.py [--minutes 10] [--keep DIR] [--no-csv] [--no-plots]

Stages (each timed inside the replay itself, see ``summary.yaml`` -> ``timing``):

* read: the MCAP file's records of the mapped topics (chunks decompressed), raw bytes per message;
* decode: header stamps and mapped fields of every message (batch CDR decoding with numpy);
* filter: the EKF steps (``Estimator.step``), the part the bag tools do not own;
* build: the output messages of every step (``interface.estimate_messages``);
* encode+write: serialising the four output topics and writing the output MCAP;
* csv, plots: the table and the PNG figures.

For comparison the same input bag is also read and decoded with rosbags alone (its Reader and
``deserialize_cdr``), which is what a straightforward replay would do. Messages per second count
the input messages of the mapped topics (read, decode) or the output messages (build,
encode+write); the real-time factor is the bag's duration over the stage's time.
"""
from __future__ import annotations

import argparse
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

from machine import describe  # benchmarks/machine.py (run as a script from any folder)

ROOT = Path(__file__).resolve().parents[1]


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


def run_child(bag: str, out: str, config: str, csv: bool, plots: bool) -> int:
    import json

    from vehicle_estimator import bags
    t0 = time.perf_counter()
    res = bags.replay(bag, config, out, csv=csv, plots=plots, keep_table=False)
    wall = time.perf_counter() - t0
    print(json.dumps({'wall': wall, 'timing': res.summary['timing'], 'steps': res.steps,
                      'mapped_messages': sum(v['messages'] for v in res.summary['topics'].values()),
                      'topics': sorted(res.summary['topics']), 'error': str(res.read_error or ''),
                      'rss_mb': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == '--child':
        return run_child(argv[1], argv[2], argv[3], '--no-csv' not in argv, '--no-plots' not in argv)
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--minutes', type=float, default=10.0, help='length of the bag (default: 10)')
    ap.add_argument('--scenario', default='cog_identification')
    ap.add_argument('--config', default=str(ROOT / 'config' / 'estimator.yaml'))
    ap.add_argument('--keep', default=None, help='keep the bag and outputs in this folder')
    ap.add_argument('--no-csv', action='store_true')
    ap.add_argument('--no-plots', action='store_true')
    ap.add_argument('--bag', default=None, help='replay this bag instead of simulating one')
    args = ap.parse_args(argv)

    import vehicle_source_sim as vss
    from vehicle_estimator import bags

    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix='replay_bench_'))
    work.mkdir(parents=True, exist_ok=True)
    bag = work / 'bag'
    out = work / 'out'
    for p in (bag, out):
        if p.exists():
            shutil.rmtree(p)
    print(f'machine: {describe()}')
    if args.bag:
        bag = Path(args.bag)
        info = bags.open_bag(bag)
        n_in = sum(t.count or 0 for t in info.topics.values())
        st = info.info.get('duration', {}).get('nanoseconds', 0) / 1e9
        duration = st + 0.02
        print(f'bag: {bag}, {n_in} messages')
    else:
        t0 = time.perf_counter()
        sim = vss.simulate(args.scenario, seed=101, duration=args.minutes * 60.0)
        t1 = time.perf_counter()
        bags.write_sim_bag(sim, bag)
        t2 = time.perf_counter()
        info = bags.open_bag(bag)
        n_in = sum(t.count for t in info.topics.values())
        size = sum(f.stat().st_size for f in info.files)
        duration = sim.t[-1] + sim.T
        print(f'bag: {args.scenario}, {duration:.0f} s at {1 / sim.T:.0f} Hz, {n_in} messages on {len(info.topics)} '
              f'topics, {size / 1e6:.1f} MB; simulated in {t1 - t0:.1f} s, written (sim-to-bag) in {t2 - t1:.2f} s '
              f'= {n_in / (t2 - t1):,.0f} msg/s, {duration / (t2 - t1):,.0f}x real time')
        del sim

    # the replay in a child process, so that its peak memory is its own (not the simulation's)
    import json
    import subprocess
    cmd = [sys.executable, __file__, '--child', str(bag), str(out), args.config]
    cmd += ['--no-csv'] if args.no_csv else []
    cmd += ['--no-plots'] if args.no_plots else []
    child = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.splitlines()[-1])
    wall, tm, steps, rss = child['wall'], child['timing'], child['steps'], child['rss_mb']
    n_mapped = child['mapped_messages']
    n_out = 4 * steps
    rows = [
        ('read (MCAP records)', tm['read_s'], n_mapped),
        ('decode (batch CDR)', tm['decode_s'], n_mapped),
        ('filter (Estimator.step)', tm['filter_s'], steps),
        ('build (estimate_messages)', tm['build_messages_s'], n_out),
        ('encode + write output MCAP', tm['encode_write_s'], n_out),
        ('csv table', tm['csv_s'], steps),
        ('plots', tm['plots_s'], steps),
    ]
    other = wall - sum(r[1] for r in rows)
    print(f'\nreplay of {steps} steps ({n_mapped} input messages on the mapped topics, {n_out} output messages):')
    print(f'  {"stage":30s} {"seconds":>9s} {"items/s":>12s} {"x real time":>12s}')
    for name, sec, n in rows:
        if sec <= 0:
            continue
        unit = 'steps' if 'filter' in name or name in ('csv table', 'plots') else 'msg'
        print(f'  {name:30s} {sec:9.3f} {n / sec:>10,.0f}/{unit[0]} {duration / sec:>12,.0f}')
    print(f'  {"other (set-up, timeline, summary)":30s} {other:9.3f}')
    print(f'  {"end to end":30s} {wall:9.3f} {"":>12s} {duration / wall:>12,.1f}')
    io = tm['read_s'] + tm['decode_s'] + tm['encode_write_s']
    io_all = io + tm['build_messages_s']
    print(f'\n  bag I/O alone (read + decode + encode/write): {io:.3f} s = {duration / io:,.0f}x real time; '
          f'with building the output messages: {duration / io_all:,.0f}x')
    print(f'  the filter: {tm["filter_s"] / steps * 1e6:.0f} us per step = {duration / tm["filter_s"]:,.0f}x real time')
    print(f'  end to end without the filter: {wall - tm["filter_s"]:.3f} s = '
          f'{duration / (wall - tm["filter_s"]):,.0f}x real time')

    secs, n = rosbags_decode(bag, set(child['topics']))
    ours = tm['read_s'] + tm['decode_s']
    print(f'\n  peer: rosbags Reader + deserialize_cdr of the same {n} messages: {secs:.3f} s = {n / secs:,.0f} msg/s '
          f'({secs / ours:.1f}x the time of read + decode here, {n_mapped / ours:,.0f} msg/s)')
    print(f'  peak RSS of the replay process: {rss:.0f} MB')
    if child['error']:
        print(f'error: {child["error"]}')
        return 1
    if not args.keep:
        shutil.rmtree(work)
    return 0


if __name__ == '__main__':
    sys.exit(main())
