"""Fleet replay on Dask distributed: logs per second with 1 and 2 workers (the scaling ratio), and
the engine's overhead per log against a plain single replay.

    .venv/bin/python benchmarks/fleet_bench.py [--logs 12] [--seconds 20] [--minutes 10] [--repeat 3]

Logs: 50 Hz simulator bags (cog_identification, generated on the fly), of 3 vehicles. For 1 and 2
workers a local cluster is started (its start and the workers' warm-up timed apart: paid once per
run, not per log), then ``replay_fleet`` over all logs into a fresh dataset, ``--repeat`` times:
logs/s is the median over the repeats of logs / wall time of the call (from the first task
submitted to the parameter histories written; no report). Overhead: one ``--minutes`` log through
the 1-worker cluster (a dataset of one log: hashing, scheduling, the Parquet partitions, the
summary row) against ``bags.replay`` of the same log in this process with the same outputs
(``parquet=True``, no CSV, no plots), both warm, interleaved, medians of ``--repeat``; the
fleet's time is also split into the replay call inside the worker and the rest.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import describe  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
CONFIG = str(REPO / 'config' / 'estimator.yaml')


def make_logs(root: Path, n: int, seconds: float) -> list[Path]:
    import vehicle_source_sim as vss
    from vehicle_estimator import bags
    out = []
    for i in range(n):
        sim = vss.simulate('cog_identification', seed=500 + i, duration=seconds)
        out.append(bags.write_sim_bag(sim, root / f'car{i % 3}' / f'log{i:03d}', start_ns=i * 10**12))
    return out


def timed_fleet(specs, out: Path, address: str) -> float:
    from vehicle_estimator.fleet import replay_fleet
    t0 = time.perf_counter()
    res = replay_fleet(specs, out, scheduler=address, report=False)
    wall = time.perf_counter() - t0
    assert not res.bad and len(res.rows) == len(specs), [r['error'] for r in res.bad]
    return wall


def throughput(specs, tmp: Path, workers: int, repeat: int) -> tuple[float, float]:
    """(median logs/s, cluster start + warm-up s) with ``workers`` workers."""
    from vehicle_estimator.fleet.engine import cluster
    t0 = time.perf_counter()
    with cluster(None, workers, (CONFIG,)) as client:
        start = time.perf_counter() - t0
        walls = [timed_fleet(specs, tmp / f'w{workers}-{k}', client.scheduler.address) for k in range(repeat)]
    rate = len(specs) / statistics.median(walls)
    print(f'{workers} worker(s): {rate:.2f} logs/s (median of {repeat}; walls {", ".join(f"{w:.2f}" for w in walls)} s '
          f'for {len(specs)} logs); cluster start + warm-up {start:.1f} s')
    return rate, start


def overhead(bag: Path, tmp: Path, repeat: int) -> None:
    """Plain replays and 1-worker fleet runs of ``bag``, interleaved (the machine's load drifts);
    the fleet's time split into the replay call inside the worker (its summary.yaml total_s) and
    the rest: hashing, scheduling, the partitions and the summary row, the histories."""
    import yaml

    from vehicle_estimator import bags
    from vehicle_estimator.fleet import load_manifest
    from vehicle_estimator.fleet.engine import cluster
    bags.replay(bag, CONFIG, tmp / 'warm', csv=False, parquet=True, plots=False, keep_table=False)
    specs = load_manifest([str(bag)], config=CONFIG, vehicle='long')
    plain, fleet, inner = [], [], []
    with cluster(None, 1, (CONFIG,)) as client:
        for k in range(repeat):
            t0 = time.perf_counter()
            bags.replay(bag, CONFIG, tmp / f'plain{k}', csv=False, parquet=True, plots=False, keep_table=False)
            plain.append(time.perf_counter() - t0)
            out = tmp / f'fleet{k}'
            fleet.append(timed_fleet(specs, out, client.scheduler.address))
            s = yaml.safe_load(next((out / 'replays').rglob('summary.yaml')).read_text())
            inner.append(float(s['timing']['total_s']))
    p, f, i = statistics.median(plain), statistics.median(fleet), statistics.median(inner)
    rest = statistics.median([a - b for a, b in zip(fleet, inner)])
    print(f'overhead, one {bag.name} log ({repeat} interleaved runs): plain replay {p:.2f} s ({_list(plain)}); '
          f'fleet on 1 worker {f:.2f} s ({_list(fleet)}): {100 * (f - p) / p:+.1f} %; of it the replay call in the '
          f'worker {i:.2f} s ({_list(inner)}), the rest (engine, hash, partitions) {rest:.2f} s = '
          f'{100 * rest / p:.1f} % of the plain replay')


def _list(xs: list[float]) -> str:
    return ', '.join(f'{x:.2f}' for x in xs)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--logs', type=int, default=12)
    ap.add_argument('--seconds', type=float, default=20.0, help='length of each log of the throughput runs')
    ap.add_argument('--minutes', type=float, default=10.0, help='length of the log of the overhead run')
    ap.add_argument('--repeat', type=int, default=5)
    args = ap.parse_args(argv)
    print(describe(), f'load average {" ".join(f"{x:.1f}" for x in os.getloadavg())}')
    with tempfile.TemporaryDirectory(prefix='fleet-bench-') as tmp_s:
        tmp = Path(tmp_s)
        t0 = time.perf_counter()
        logs = make_logs(tmp / 'logs', args.logs, args.seconds)
        print(f'{args.logs} logs of {args.seconds:.0f} s generated in {time.perf_counter() - t0:.1f} s')
        from vehicle_estimator.fleet import load_manifest
        specs = load_manifest([str(p) for p in logs], config=CONFIG)
        r1, _ = throughput(specs, tmp, 1, args.repeat)
        r2, _ = throughput(specs, tmp, 2, args.repeat)
        print(f'scaling ratio 2 / 1 workers: {r2 / r1:.2f}')
        long = make_logs(tmp / 'long', 1, args.minutes * 60.0)[0]
        overhead(long, tmp, args.repeat)
    print(f'load average after {" ".join(f"{x:.1f}" for x in os.getloadavg())}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
