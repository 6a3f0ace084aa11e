"""``vehicle-estimator``: command-line tools over the ROS-free core."""
from __future__ import annotations

import argparse
import os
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


def _compile(args: argparse.Namespace) -> int:
    """Run every compiled path once on a short simulator run, so that numba compiles them into
    its cache now (about 30 s on a fresh install) and not at the first node start or replay; the
    configuration's linearisation is built as native code too (``model/native.py``, ~1 s)."""
    import contextlib
    import io
    import tempfile
    import time

    import numpy as np

    from . import config as cfg
    from .estimator import Estimator
    t0 = time.perf_counter()
    config = str(cfg.resolve_path(args.config))
    with tempfile.TemporaryDirectory(prefix='vehicle-estimator-compile-') as tmp:
        bag, out = f'{tmp}/bag', f'{tmp}/out'
        # the simulator; then bag reading, the block path, the smoother and the CSV writer
        for argv in (['sim-to-bag', 'step_steer', '--out', bag, '--duration', '1'],
                     ['replay', bag, '--config', config, '--out', out, '--no-plots', '--quiet', '--smooth']):
            said = io.StringIO()
            with contextlib.redirect_stdout(said):
                rc = main(argv)
            if rc:
                print(said.getvalue(), end='')
                return rc
    est = Estimator(cfg.load(config))                                   # the nodes' per-sample path
    est.step(np.zeros(len(est.sensor_names)), 0.0, 15.0)
    print(f'compiled paths ready in {time.perf_counter() - t0:.1f} s (numba cache); Jacobians by '
          f'{est.ekf.jacobians}')
    return 0


def _ros_api(args: argparse.Namespace) -> int:
    from .nodes.ekf_parameters import markdown
    if args.out == '-':
        sys.stdout.write(markdown())
    else:                                   # all or nothing: a temporary file renamed
        tmp = f'{args.out}.tmp'
        with open(tmp, 'w') as fh:
            fh.write(markdown())
        os.replace(tmp, args.out)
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
    c = sub.add_parser('compile', help='compile the numerics (numba) into their cache now, not at the first '
                                       'node start or replay (about 30 s on a fresh install, then ~2 s)')
    c.add_argument('--config', default='config/estimator.yaml', help='configuration to run (default: '
                                                                      'config/estimator.yaml)')
    c.set_defaults(func=_compile)
    a = sub.add_parser('ros-api', help="write ekf_node's topics, services and parameters as markdown "
                                       '(docs/ros_api.md), from the declarations')
    a.add_argument('--out', default='-', help='file to write (default: standard output)')
    a.set_defaults(func=_ros_api)
    from .bags.cli import add_commands
    add_commands(sub)
    from .fleet.cli import add_commands as add_fleet
    add_fleet(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from .bags.cli import BAG_COMMANDS, run
    if args.command in (*BAG_COMMANDS, 'fleet'):
        return run(args)
    return args.func(args)


if __name__ == '__main__':
    sys.exit(main())
