"""The accuracy suite (vehicle_estimator/experiments/accuracy.py): every vehicle, scenario and
sensor set through the user's workflow; the tables of docs/accuracy.md (the CommonRoad
multi-body model's cars, experiments/commonroad.py, with --vehicles cr_bmw_320i ...).

    .venv/bin/python benchmarks/accuracy.py [--vehicles ...] [--scenarios ...] [--sensors imu esc 4acc]
                                            [--w wheels|odometry] [--work DIR] [--markdown docs/accuracy_table.md]

Logs, configurations, mappings, noise files and replays are kept under --work (default: a
temporary folder); on a 2-core machine the suite takes about 4 minutes for the source vehicles,
3 for CommonRoad's.
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from machine import describe  # benchmarks/machine.py (run as a script from any folder)

from vehicle_estimator.experiments import accuracy as acc

VARIANTS = (('ekf_truth', 'EKF, truth matrices'), ('ekf_log', 'EKF, log-only matrices'),
            ('ekf_adaptive', 'EKF adaptive noise'), ('linear', 'linear KF'), ('zero', 'sideslip = 0'))
LINEAR = [v for v, _ in VARIANTS].index('linear')


def table(rows: list[acc.Row]) -> list[str]:
    lines = ['| vehicle | scenario | sensors | ' + ' | '.join(f'{label}: sideslip (deg)' for _, label in VARIANTS)
             + ' | EKF/linear | EKF truth: v (m/s), r (rad/s), roll (rad) | mean NIS/dof (truth, log-only, adaptive) |',
             '|---|---|---|' + '---|' * (len(VARIANTS) + 3)]
    for r in rows:
        side = [np.degrees(r.rms[v]['sideslip']) if v in r.rms else np.nan for v, _ in VARIANTS]
        e = r.rms['ekf_truth']
        lines.append(f'| {r.vehicle} | {r.scenario} | {r.sensors} | ' + ' | '.join(f'{x:.3f}' for x in side)
                     + f' | {side[0] / side[LINEAR]:.2f} | {e["v"]:.4f}, {e["r"]:.4f}, {e["roll"]:.5f} | '
                     + ', '.join(f'{r.nis.get(v, np.nan):.2f}' for v in ('ekf_truth', 'ekf_log', 'ekf_adaptive')) + ' |')
    return lines


def nis_band_table(rows: list[acc.Row], work) -> list[str]:
    """Per log, the log-only design's mean NIS against the 95 % chi-square band (done-when item
    'NIS in band'), as the replay's summary.yaml gives them: the vehicle's design (identified on
    its random-steer log) and the design identified on this log itself (``own_log_design``)."""
    import yaml
    lines = ['| vehicle | scenario | sensors | 95 % band | design from random steer: mean NIS | inside | '
             'design from this log: mean NIS | inside | its sideslip (deg) |', '|---|---|---|---|---|---|---|---|---|']
    inside = [0, 0]
    for r in rows:
        summary = Path(work) / r.vehicle / f'out_{r.scenario}_{r.sensors}_log' / 'summary.yaml'
        c = yaml.safe_load(summary.read_text())['consistency']
        own = acc.own_log_design(acc.find_vehicle(r.vehicle), r.scenario, r.sensors, Path(work))
        lo, hi = c['band_95']
        inside = [inside[0] + bool(c['inside_band']), inside[1] + own['inside']]
        lines.append(f'| {r.vehicle} | {r.scenario} | {r.sensors} | {lo:.3f}-{hi:.3f} | {c["mean_nis"]:.3f} | '
                     f'{"yes" if c["inside_band"] else "no"} | {own["mean_nis"]:.3f} | {"yes" if own["inside"] else "no"} | '
                     f'{np.degrees(own["sideslip"]):.3f} |')
    return lines + ['', f'inside the band: {inside[0]} of {len(rows)} with the design from random steer, '
                        f'{inside[1]} of {len(rows)} with the design from the log itself']


def stiffness_table(vehicles, sensor_sets, work, w='wheels') -> list[str]:
    from pathlib import Path
    lines = ['| vehicle | sensors | C_alpha_f: final ± 1σ (truth) | error | C_alpha_r: final ± 1σ (truth) | error |',
             '|---|---|---|---|---|---|']
    for vn in vehicles:
        for s in sensor_sets:
            r = acc.adapt_stiffness(acc.find_vehicle(vn), s, Path(work) / vn / f'noise_{s}_truth.yaml', Path(work), w=w)
            lines.append(f'| {vn} | {s} | ' + ' | '.join(
                f'{v["final"]:.0f} ± {v["std"]:.0f} ({v["truth"]:.0f}) | {100 * (v["final"] / v["truth"] - 1):+.1f} %'
                for v in r.values()) + ' |')
    return lines


def smoother_table(vehicles, sensor_sets, work, w='wheels') -> list[str]:
    """Issue 23 on the random-steer logs: forward EKF vs RTS smoother (sideslip RMS), adapted
    EKF (``adapt_stiffness``) vs maximum-likelihood fit (cornering stiffnesses)."""
    lines = ['| vehicle | sensors | sideslip RMS (deg): EKF | smoother | ratio | C_alpha_f error: adapted EKF | ML fit '
             '(± 1σ) | C_alpha_r error: adapted EKF | ML fit (± 1σ) | fit verdict |',
             '|---|---|---|---|---|---|---|---|---|---|']
    for vn in vehicles:
        for s in sensor_sets:
            v, noise = acc.find_vehicle(vn), Path(work) / vn / f'noise_{s}_truth.yaml'
            adapted = acc.adapt_stiffness(v, s, noise, Path(work), w=w)
            r = acc.smoother_and_fit(v, s, noise, Path(work))
            cells = []
            for k in ('C_alpha_f', 'C_alpha_r'):
                f, a = r['fit'][k], adapted[k]
                cells += [f'{100 * (a["final"] / a["truth"] - 1):+.1f} %',
                          f'{100 * (f["value"] / f["truth"] - 1):+.1f} % (± {100 * f["std"] / f["truth"]:.1f} %)']
            side = np.degrees([r['sideslip'], r['sideslip_smooth']])
            lines.append(f'| {vn} | {s} | {side[0]:.3f} | {side[1]:.3f} | {side[1] / side[0]:.2f} | '
                         + ' | '.join(cells) + f' | {r["verdict"]} |')
    return lines


def suite_lines(rows: list[acc.Row], stiff: list[str], nis: list[str]) -> list[str]:
    """The suite's tables: the source-simulator vehicles, CommonRoad's (a table of their own), the
    adapted stiffnesses, the NIS bands."""
    own = [r for r in rows if r.vehicle in acc.VEHICLES]
    other = [r for r in rows if r.vehicle not in acc.VEHICLES]
    lines = []
    for part in (own, other):
        lines += (table(part) + ['']) if part else []
    return lines + stiff + [''] + nis


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--vehicles', nargs='+', default=list(acc.VEHICLES),
                    help='source-simulator vehicles and/or CommonRoad ones (cr_*: the [validate] extra)')
    ap.add_argument('--scenarios', nargs='+', default=list(acc.SCENARIOS))
    ap.add_argument('--sensors', nargs='+', default=list(acc.SENSOR_SETS))
    ap.add_argument('--work', default=None)
    ap.add_argument('--markdown', default=None, help='write the table here')
    ap.add_argument('--json', default=None, help='write the rows here')
    ap.add_argument('--no-adaptive', action='store_true', help='skip the "EKF adaptive noise" replays')
    ap.add_argument('--w', choices=acc.W_INPUTS, default='wheels',
                    help='w from the driven wheels (the odometry where they disagree) and w_free from the free '
                         'ones, the driven wheels alone, or the odometry alone')
    ap.add_argument('--smoother', action='store_true',
                    help='only the smoother / maximum-likelihood table (random steer; issue 23)')
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix='accuracy-') as tmp:
        work = args.work or tmp
        if args.smoother:
            for vn in args.vehicles:
                for s in args.sensors:
                    acc.design_noise(acc.find_vehicle(vn), s, Path(work), w=args.w)
            rows, body = [], smoother_table(args.vehicles, args.sensors, work, args.w)
        else:
            rows = acc.suite(args.vehicles, args.scenarios, args.sensors, work, adaptive=not args.no_adaptive,
                             w=args.w)
            body = suite_lines(rows, stiffness_table(args.vehicles, args.sensors, work, args.w),
                               nis_band_table(rows, work))
    lines = [f'machine: {describe()}; {time.perf_counter() - t0:.0f} s', ''] + body
    print('\n'.join(lines))
    if args.markdown:
        with open(args.markdown, 'w') as f:
            f.write('\n'.join(lines) + '\n')
    if args.json:
        with open(args.json, 'w') as f:
            json.dump([r.__dict__ for r in rows], f, indent=1)


if __name__ == '__main__':
    main()
