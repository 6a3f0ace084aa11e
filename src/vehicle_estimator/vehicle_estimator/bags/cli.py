"""Subcommands of ``vehicle-estimator`` for bags: sim-to-bag, make-sample-bags, bag-info, identify,
replay. Exit status: 0 done; 2 bad input (bag, mapping, configuration) or outputs that cannot be
written, message on stderr; 3 the bag was damaged or cut off: replayed up to the damage, outputs
kept; 4 a degraded replay under --strict; 130 / 143 SIGINT / SIGTERM, nothing written."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .. import signals
from ..errors import ConfigError
from ..filters import NoiseMatrixError
from .errors import BagError
from .smooth import LAG_S

SAMPLE_BAGS = (
    # (folder name, scenario, seed, perturbation): seeds of experiments.design.Design
    ('noise_identification_seed1', 'noise_identification', 1, {}),
    ('noise_identification_seed1_h_b_lambda0.2', 'noise_identification', 1, {'h': 0.2, 'b': 0.2}),
    ('cog_identification_seed101', 'cog_identification', 101, {}),
)


def _perturb(text: str | None) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in (text or '').split(','):
        item = item.strip()
        if not item:
            continue
        name, sep, value = item.partition('=')
        try:
            out[name.strip()] = float(value) if sep else 0.2
        except ValueError:
            raise argparse.ArgumentTypeError(f'--perturb: expected name=lambda[,name=lambda], got {item!r}') from None
    return out


def _names(text: str | None) -> tuple[str, ...]:
    return tuple(s.strip() for s in (text or '').replace(' ', ',').split(',') if s.strip())


def cmd_sim_to_bag(args: argparse.Namespace) -> int:
    import vehicle_source_sim as vss

    from .simbag import write_sim_bag
    try:
        sim = vss.simulate(args.scenario, seed=args.seed, duration=args.duration, perturb=_perturb(args.perturb),
                           T=args.T)
    except (ValueError, vss.ConfigError, vss.SimulationError) as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    out = write_sim_bag(sim, args.out, start_ns=int(round(args.start_time * 1e9)), overwrite=args.force)
    print(f'{out}: {args.scenario} seed {args.seed}, {sim.N} samples ({sim.t[-1]:.2f} s)')
    return 0


def make_sample_bags(out: str | Path = 'bags', force: bool = False) -> list[Path]:
    import vehicle_source_sim as vss

    from .simbag import write_sim_bag
    paths = []
    for name, scenario, seed, perturb in SAMPLE_BAGS:
        sim = vss.simulate(scenario, seed=seed, perturb=perturb or None)
        paths.append(write_sim_bag(sim, Path(out) / name, overwrite=force))
    return paths


def cmd_make_sample_bags(args: argparse.Namespace) -> int:
    for p in make_sample_bags(args.out, args.force):
        size = sum(f.stat().st_size for f in p.iterdir())
        print(f'{p}  ({size / 1024:.0f} KiB)')
    return 0


def cmd_bag_info(args: argparse.Namespace) -> int:
    from . import cdr
    from .bagfile import open_bag
    from .simbag import read_description
    bag = open_bag(args.bag)
    print(f'{bag.path}: {bag.storage}, {len(bag.files)} file(s)')
    print(bag.describe())
    desc = read_description(bag.custom_data)
    if desc:
        print(f'run: {desc.get("scenario")} seed {desc.get("seed")} T {desc.get("T")} perturb {desc.get("perturb")}')
    if args.fields:
        store = bag.typestore
        for t in sorted(bag.topics.values(), key=lambda t: t.name):
            if t.type in store.fielddefs:
                print(f'{t.name} [{t.type}]:')
                for f in cdr.list_fields(store, t.type):
                    print(f'    {f}')
    return 0


def cmd_identify(args: argparse.Namespace) -> int:
    from .identify import ALL_SENSORS, default_name
    from .identify import run as identify
    from .mapping import load as load_mapping
    params = _names(args.parameters)
    sensors = _names(args.sensors) or ALL_SENSORS
    mapping = load_mapping(args.mapping) if args.mapping else None
    config = None
    if args.config:
        from .. import config as cfg
        config = cfg.load(cfg.resolve_path(args.config))
        if args.sensors:
            raise ConfigError('--sensors and --config: the configuration names the sensors')
    res = identify(args.bags, params, sensors, lambda_mod=args.lambda_mod, reference=args.reference or (),
                    lam=args.lam, mapping=mapping, center=args.center, T=args.T, propagation=args.propagation,
                    config=config)
    out = Path(args.out) if args.out else Path('out/noise') / default_name(params, res.lam, args.lambda_mod)
    if out.is_dir() or str(args.out or '').endswith('/'):
        out = out / default_name(params, res.lam, args.lambda_mod)
    res.noise.save(out)
    print(res.report)
    print(f'wrote {out}')
    return 0


def _unit(quantity: str) -> str:
    """The SI unit of an RMS error's quantity (u, linear_v, sideslip_cog, fz_front_left, h_smooth, ...)."""
    from ..model import SPECS
    from .plots import UNITS
    q = quantity.removeprefix('linear_').removesuffix('_smooth')
    if q in SPECS:
        return SPECS[q].unit
    return 'N' if q.startswith('fz_') else UNITS.get(q, 'rad')


def cmd_replay(args: argparse.Namespace) -> int:
    from .replay import replay
    res = replay(args.bag, args.config, args.out, mapping=args.mapping, noise=args.noise,
                 csv=args.format == 'csv' and not args.no_csv, parquet=args.format == 'parquet',
                 plots=not args.no_plots, overwrite=args.force, keep_table=False, baseline=args.baseline,
                 smooth=args.smooth_lag if args.smooth else None,
                 progress=None if args.quiet else (lambda m: print(m, file=sys.stderr)))
    s = res.summary
    st = s['steps']
    print(f'{res.out}: {st["estimated"]} steps in {st["segments"]} segment(s) over {st["duration_s"]:.2f} s '
          f'({st["skipped_no_input"]} skipped without inputs); real-time factor {s["timing"]["real_time_factor"]}')
    for k, v in s['rms_vs_truth'].items():
        against = f' (against {v["estimate"]})' if v.get('estimate', k) != k else ''
        slow = v.get('left_out_below_min_speed')
        standing = f'; {slow} samples below 1 m/s left out' if slow else ''
        print(f'  RMS error {k:>24s}: {v["rms"]:.4g} {_unit(k)}{against}{standing}')
    for k, v in s.get('parameters', {}).items():
        print(f'  {k:>26s}: {v["final"]:.6g} +- {v["std"]:.2g} (final, 1 sigma)')
    for w in s['warnings']:
        print(f'warning: {w}', file=sys.stderr)
    if res.read_error is not None:
        print(f'error: {res.read_error}\nthe outputs in {res.out} cover the part read before the damage',
              file=sys.stderr)
        return 3
    if args.strict and s['warnings']:
        print(f'error: {len(s["warnings"])} warning(s) and --strict: the run is degraded', file=sys.stderr)
        return 4
    return 0


def cmd_fit(args: argparse.Namespace) -> int:
    from .fit import run as fit
    from .. import config as cfg
    result, paths = fit(list(args.log), cfg.resolve_path(args.config), _names(args.parameters), args.out,
                        mapping=args.mapping, overwrite=args.force)
    for name, v, s, s0 in zip(result.names, result.values, result.std, result.start):
        print(f'{name:>10s} = {v:.6g} ± {s:.3g} (1σ, {100 * s / abs(v):.1f} %; started at {s0:.6g})')
    ident = result.identifiability
    print(f'negative log-likelihood {result.nll_start:.6g} -> {result.nll:.6g} over {result.steps} steps, '
          f'{result.evaluations} evaluations; {ident["verdict"]} (condition number {ident["condition_number"]:.3g})')
    for f in ident['flat_directions']:
        print(f'  flat direction (1σ {100 * f["relative_std"]:.0f} %): {f["direction"]}')
    for c in ident['strong_correlations']:
        print(f'  correlated: {c["parameters"][0]}, {c["parameters"][1]}: {c["correlation"]:+.3f}')
    for e in ident['at_search_bound']:
        lo, hi = e['search_box']
        print(f'warning: {e["parameter"]} ended at the edge of its search box [{lo:.6g}, {hi:.6g}]: the '
              f'likelihood falls beyond it, so this is no optimum and its sigma means nothing; start it nearer',
              file=sys.stderr)
    if not result.converged:
        print(f'warning: the optimizer did not converge: {result.message}', file=sys.stderr)
    print(f'wrote {", ".join(str(p) for p in paths.values())}')
    return 0 if result.converged and not ident['at_search_bound'] else 4


def add_commands(sub: argparse._SubParsersAction) -> None:
    s = sub.add_parser('sim-to-bag', help='write a simulator scenario straight to an MCAP bag (rosbag2 folder)')
    s.add_argument('scenario', help='scenario name (noise_identification, step_steer, cog_identification, '
                                    'multi_parameter)')
    s.add_argument('--out', required=True, help='output bag folder')
    s.add_argument('--seed', type=int, default=0, help='random seed (default: 0)')
    s.add_argument('--duration', type=float, default=None, help='s (default: the scenario\'s)')
    s.add_argument('--perturb', default=None, help='parameters to vary, name=lambda,... (e.g. h=0.2,b=0.2); '
                                                   'adds /vehicle/true_parameters')
    s.add_argument('--T', type=float, default=0.02, help='sample time, s (default: 0.02)')
    s.add_argument('--start-time', type=float, default=0.0, help='stamp of the first sample, s (default: 0)')
    s.add_argument('--force', action='store_true', help='overwrite an existing bag')
    s.set_defaults(func=cmd_sim_to_bag)

    m = sub.add_parser('make-sample-bags', help='(re)write the sample bags under bags/')
    m.add_argument('--out', default='bags', help='folder (default: bags)')
    m.add_argument('--force', action='store_true', help='overwrite existing bags')
    m.set_defaults(func=cmd_make_sample_bags)

    b = sub.add_parser('bag-info', help='topics, types and counts of a bag (--fields: numeric field paths)')
    b.add_argument('bag')
    b.add_argument('--fields', action='store_true', help='list the numeric field paths of every topic')
    b.set_defaults(func=cmd_bag_info)

    i = sub.add_parser('identify', help='noise matrices Q, R, S from bags (writes the file the EKF node loads)')
    i.add_argument('bags', nargs='*', help='bag(s); several are pooled')
    i.add_argument('--parameters', default='', help='adapted parameters of the parameter blocks, e.g. h,b')
    i.add_argument('--sensors', default='', help='sensor set (default: the six standard sensors)')
    i.add_argument('--lambda-mod', type=float, default=None, dest='lambda_mod',
                   help='build nominal matrices (Sec. 4.5) scaled by this; for logs without ground truth')
    i.add_argument('--reference', nargs='+', default=None, help='reference bag(s) with ground truth for --lambda-mod')
    i.add_argument('--lambda', type=float, default=None, dest='lam',
                   help='lambda of the parameter perturbation, when the bag does not record it')
    i.add_argument('--mapping', default=None, help='mapping file for bags with other topics')
    i.add_argument('--center', action='store_true', help='covariances about the mean instead of second moments')
    i.add_argument('--T', type=float, default=None, help='sample time, s (default: from the bag)')
    i.add_argument('--config', default=None,
                   help='your estimator configuration: its vehicle, sensors (positions from the mapping where it '
                        'gives them), model options and filter form every residual; a log without ground truth '
                        'then gets R from its own noise floors and Q from your vehicle (see docs)')
    i.add_argument('--propagation', default=None,
                   help="the filter's filter.discretisation/filter.inputs, whose model errors Q and S describe: "
                        "rk4/interval (default; with --config the configuration's), rk4/held, euler/interval or "
                        "euler/held (the paper's (21))")
    i.add_argument('--out', '-o', default=None, help='output file or folder (default: out/noise/<name>.yaml)')
    i.set_defaults(func=cmd_identify)

    r = sub.add_parser('replay', help='replay a bag through the EKF as fast as possible; MCAP, CSV and PNG out')
    r.add_argument('bag')
    r.add_argument('--config', required=True, help='estimator configuration (e.g. config/estimator.yaml)')
    r.add_argument('--out', required=True, help='output folder')
    r.add_argument('--mapping', default=None, help='mapping file (default: the suite\'s own topics)')
    r.add_argument('--noise', default=None, help='noise-matrix file (default: the configuration\'s noise.file)')
    r.add_argument('--no-plots', action='store_true')
    r.add_argument('--strict', action='store_true',
                   help='exit with status 4 when the replay warns (a degraded run: channels missing, the filter '
                        'suspect or diverged, inputs rejected, ...); the outputs are written all the same')
    r.add_argument('--baseline', choices=('linear',), default=None,
                   help='also run the linear speed-scheduled Kalman filter (linear tyres, the EKF\'s noise for its '
                        'states) on the same timeline: linear_* columns and RMS errors beside the EKF\'s')
    r.add_argument('--smooth', action='store_true',
                   help='also run the RTS smoother over the filter\'s pass: *_smooth, *_smooth_std columns and RMS '
                        'errors beside the filter\'s, /estimator/state/smoothed and /estimator/parameters/smoothed '
                        'in the estimates bag (docs/replay.md)')
    r.add_argument('--smooth-lag', type=float, default=LAG_S, metavar='SECONDS',
                   help=f'with --smooth: each smoothed step sees at least this much of the log after it (default: '
                        f'{LAG_S:g}; memory grows with it)')
    r.add_argument('--no-csv', action='store_true')
    r.add_argument('--format', choices=('csv', 'parquet'), default='csv',
                   help='the per-step table as estimates.csv (default) or estimates.parquet (typed columns; needs '
                        'the [fleet] extra, pyarrow)')
    r.add_argument('--force', action='store_true', help='replace outputs in a non-empty --out')
    r.add_argument('--quiet', action='store_true')
    r.set_defaults(func=cmd_replay)
    _add_fit(sub)


def _add_fit(sub: argparse._SubParsersAction) -> None:
    f = sub.add_parser('fit', help='maximum-likelihood fit of vehicle parameters over whole logs (the non-adaptive '
                                   'filter\'s innovations); writes fit.yaml, fitted_config.yaml, profiles.png')
    f.add_argument('log', nargs='+', help='one log, or several of the same car (fitted together)')
    f.add_argument('--config', required=True, help='estimator configuration; its vehicle values are the start')
    f.add_argument('--mapping', default=None, help='mapping file (default: the suite\'s own topics)')
    f.add_argument('--parameters', required=True, help='parameters to fit, e.g. C_alpha_f,C_alpha_r,h,b')
    f.add_argument('--out', default='out/fit', help='output folder (default: out/fit)')
    f.add_argument('--force', action='store_true', help='replace outputs in a non-empty --out')
    f.set_defaults(func=cmd_fit)


def run(args: argparse.Namespace) -> int:
    """Run a bag subcommand; expected errors become a message and status 2, SIGINT and SIGTERM
    status 130 and 143 with nothing written (``signals``)."""
    with signals.interruptible():
        try:
            rc = args.func(args)
            signals.check()
            return rc
        except signals.Interrupted as exc:
            return _interrupted(exc.signum)
        except SystemError:                      # a signal inside compiled code surfaces as this
            if signals.received() is None:
                raise
            return _interrupted(signals.received())
        except (BagError, ConfigError, NoiseMatrixError, argparse.ArgumentTypeError) as exc:
            print(f'error: {exc}', file=sys.stderr)
            return 2
        except BrokenPipeError:                  # output piped into head & co.
            import os
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            return 0


def _interrupted(signum: int) -> int:
    import signal
    print(f'interrupted by {signal.Signals(signum).name}: the outputs of this run were not written '
          f'(earlier ones are kept)', file=sys.stderr)
    return 128 + signum


BAG_COMMANDS = ('sim-to-bag', 'make-sample-bags', 'bag-info', 'identify', 'replay', 'fit')
