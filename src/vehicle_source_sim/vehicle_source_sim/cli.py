"""Command line: ``source-sim run SCENARIO --seed N --out DIR [--plot]``, ``source-sim list``."""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from .params import ConfigError, default_config_path, load_config
from .scenarios import SCENARIOS
from .sim import simulate


def _perturb_arg(text: str) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in filter(None, (s.strip() for s in text.split(','))):
        name, sep, value = item.partition('=')
        if not sep:
            raise argparse.ArgumentTypeError(f'perturbation {item!r}: expected NAME=LAMBDA, e.g. h=0.2,b=0.2')
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f'perturbation {item!r}: lambda must be a number') from None
    return out


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='source-sim', description='Reference (source) vehicle simulator.')
    sub = ap.add_subparsers(dest='cmd', required=True)
    run = sub.add_parser('run', help='run a scenario and write its time histories')
    run.add_argument('scenario', choices=list(SCENARIOS))
    run.add_argument('--seed', type=int, default=0)
    run.add_argument('--out', type=Path, default=Path('out'))
    run.add_argument('--plot', action='store_true', help='also write PNG plots')
    run.add_argument('--duration', type=float, default=None, help='seconds (default: the scenario length)')
    run.add_argument('--T', type=float, default=0.02, help='sample interval (s)')
    run.add_argument('--dt', type=float, default=None, help='internal RK4 step (s)')
    run.add_argument('--perturb', type=_perturb_arg, default={},
                     help='parameters that drift, e.g. h=0.2,b=0.2 (lambda: relative drift per minute, 1 sigma)')
    run.add_argument('--config', type=Path, default=None,
                     help='source-vehicle YAML (default: config/source_vehicle.yaml of the source tree)')
    run.add_argument('--no-csv', action='store_true', help='write the NPZ file only')
    sub.add_parser('list', help='list the scenarios')
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.cmd == 'list':
        for name, sc in SCENARIOS.items():
            print(f'{name:22s} {sc.duration:5.1f} s  {sc.speed:4.1f} m/s  {sc.description}')
        return 0
    cfg = args.config or default_config_path()
    kw = {}
    try:
        if cfg is not None:
            params, layout, noise = load_config(cfg)
            kw = {'params': params, 'sensors': layout, 'noise': noise}
        if args.dt is not None:
            kw['dt'] = args.dt
        t0 = time.process_time()
        res = simulate(args.scenario, seed=args.seed, duration=args.duration, T=args.T, perturb=args.perturb, **kw)
        cpu = time.process_time() - t0
    except (ConfigError, ValueError) as exc:
        print(f'source-sim: error: {exc}', file=sys.stderr)
        return 2
    stem = f'{args.scenario}_seed{args.seed}'
    out = args.out
    written = [res.save_npz(out / f'{stem}.npz')]
    if not args.no_csv:
        written.append(res.to_csv(out / f'{stem}.csv'))
    if args.plot:
        from .plotting import plot_result

        written += plot_result(res, out, stem)
    print(f'{args.scenario}: {res.N} samples, T = {res.T} s, {cpu:.2f} s CPU'
          f'{" (config " + str(cfg) + ")" if cfg else ""}')
    for p in written:
        print(f'  wrote {p}')
    return 0


if __name__ == '__main__':  # pragma: no cover
    raise SystemExit(main())
