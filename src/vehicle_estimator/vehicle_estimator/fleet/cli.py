"""``vehicle-estimator fleet replay|identify``: many logs on Dask distributed (docs/fleet.md).
Exit status: 0 done; 2 bad input (manifest, configuration) or no engine; 3 some logs failed or
were damaged (the others' results are written; the summary table says which and why)."""
from __future__ import annotations

import argparse
import sys

from .errors import FleetError


def _specs(args: argparse.Namespace) -> list:
    from .manifest import load
    return load(args.logs, args.manifest, args.config, args.mapping, getattr(args, 'noise', None), args.vehicle)


def _say(args: argparse.Namespace):
    return None if args.quiet else (lambda m: print(m, file=sys.stderr))


def cmd_replay(args: argparse.Namespace) -> int:
    from .run import replay_fleet
    res = replay_fleet(_specs(args), args.out, workers=args.workers, scheduler=args.scheduler, progress=_say(args),
                       report=not args.no_report)
    counts = {v: sum(r['verdict'] == v for r in res.rows) for v in ('ok', 'degraded', 'damaged', 'failed')}
    print(f'{res.out}: {len(res.rows)} logs (' + ', '.join(f'{n} {v}' for v, n in counts.items()) + ')')
    for r in res.bad:
        print(f'error: {r["vehicle"]}/{r["log"]}: {r["error"]}', file=sys.stderr)
    if 'html' in res.paths:
        print(f'report: {res.paths["html"]}')
    return 3 if res.bad else 0


def cmd_identify(args: argparse.Namespace) -> int:
    from .identify import NOISE_DIR, format_report, identify_fleet
    params = tuple(s.strip() for s in args.parameters.split(',') if s.strip())
    results = identify_fleet(_specs(args), args.out, params, workers=args.workers, scheduler=args.scheduler,
                             progress=_say(args))
    print(format_report(results))
    print(f'wrote {args.out}/{NOISE_DIR}/<vehicle>.yaml')
    return 3 if any(r.get('error') for v in results for r in v.logs) or any(v.noise is None for v in results) else 0


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument('logs', nargs='*', help='bags or globs (quote them: "logs/**/run_*")')
    p.add_argument('--manifest', default=None, help='CSV or YAML: path, vehicle, config[, mapping, noise] per log')
    p.add_argument('--config', default=None, help='estimator configuration of logs the manifest gives none')
    p.add_argument('--mapping', default=None, help='mapping file of logs the manifest gives none')
    p.add_argument('--vehicle', default=None, help='vehicle id of the logs given as paths (default: the name of the '
                                                  'folder holding each bag)')
    p.add_argument('--out', required=True, help='the dataset folder (a rerun skips the logs complete there)')
    p.add_argument('--workers', type=int, default=2, help='worker processes of the local cluster (default: 2)')
    p.add_argument('--scheduler', default=None, help='a running Dask scheduler (tcp://host:8786) instead of a local '
                                                     'cluster; every worker must see the logs and --out')
    p.add_argument('--quiet', action='store_true', help='no progress on stderr')


def add_commands(sub: argparse._SubParsersAction) -> None:
    f = sub.add_parser('fleet', help='replay or identify many logs on Dask distributed; a Parquet dataset out')
    fs = f.add_subparsers(dest='fleet_command', required=True)
    r = fs.add_parser('replay', help='every log through the replay: per-step estimates, a summary row per log, '
                                     'parameter histories per vehicle (Parquet), a report')
    _common(r)
    r.add_argument('--noise', default=None, help='noise-matrix file of logs the manifest gives none')
    r.add_argument('--no-report', action='store_true', help='no report.png / report.html')
    r.set_defaults(func=_guarded(cmd_replay))
    i = fs.add_parser('identify', help='Q, R, S per vehicle pooled over its logs, with the per-log spread')
    _common(i)
    i.add_argument('--parameters', default='', help="adapted parameters' blocks (default: the configuration's)")
    i.set_defaults(func=_guarded(cmd_identify))


def _guarded(func):
    """``func`` with the fleet's own errors as one line and status 2 (``bags.cli.run`` handles
    the bag, configuration and signal ones)."""
    def call(args: argparse.Namespace) -> int:
        try:
            return func(args)
        except FleetError as exc:
            print(f'error: {exc}', file=sys.stderr)
            return 2
    return call
