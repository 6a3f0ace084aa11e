"""``vehicle-estimator``: command-line tools over the ROS-free core."""
from __future__ import annotations

import argparse
import sys


def _reproduce(args: argparse.Namespace) -> int:
    from .experiments.reproduce import main
    main(args.out, seeds=not args.no_repeats)
    return 0


def _design_noise(args: argparse.Namespace) -> int:
    from .experiments import experiments as ex
    from .experiments.design import Design, identify_noise
    from .experiments.reproduce import save_noise
    nd = identify_noise(Design(identification_seed=args.seed), ex.parameter_sets())
    for path in save_noise({'noise': nd}, args.out, subdir=''):
        print(path)
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='vehicle-estimator', description=__doc__)
    sub = p.add_subparsers(dest='command', required=True)
    r = sub.add_parser('reproduce', help="run every experiment of the paper's Sec. 4, write figures and a report")
    r.add_argument('--out', default='out/reproduce', help='output folder (default: out/reproduce)')
    r.add_argument('--no-repeats', action='store_true', help='skip the repetition over several seeds')
    r.set_defaults(func=_reproduce)
    d = sub.add_parser('design-noise', help="identify Q, R, S on the simulator's noise_identification run "
                                             "(Sec. 4.1) for the standard parameter sets; writes YAML files")
    d.add_argument('--out', default='config/noise', help='output folder (default: config/noise)')
    d.add_argument('--seed', type=int, default=1, help='seed of the identification run (default: 1)')
    d.set_defaults(func=_design_noise)
    from .bags.cli import add_commands
    add_commands(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from .bags.cli import BAG_COMMANDS, run
    if args.command in BAG_COMMANDS:
        return run(args)
    return args.func(args)


if __name__ == '__main__':
    sys.exit(main())
