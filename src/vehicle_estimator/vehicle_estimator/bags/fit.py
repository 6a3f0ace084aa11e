"""``vehicle-estimator fit``: the maximum-likelihood parameter fit over whole logs (issue 23).

One log, or several of the same car (the parameters that best explain all of them: their
innovation likelihoods add, each log's filter starting afresh). Each log is read once through
the replay itself (its mapping, timeline and segments: ``replay`` with the configuration's
filter, parameters not adapted), which gives every step's readings and inputs; the fit
(``identification.likelihood``) then runs the fast block filter over those arrays for every
parameter set it tries. Outputs in ``--out``, all or nothing (a staging folder moved into place
when complete, as the replay's):

* ``fit.yaml``: the fitted values with their 1 sigma (Hessian), correlations, the likelihood at
  the start and at the optimum, the identifiability verdict;
* ``fitted_config.yaml``: the configuration with the fitted values in ``vehicle`` and the fitted
  parameters no longer adapted, which the replay and the EKF node load;
* ``profiles.png``: J - J_min along each parameter through the optimum, with the Hessian's parabola.
"""
from __future__ import annotations

import copy
import os
import shutil
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .. import config as cfgmod
from ..identification.errors import IdentificationError
from ..identification.likelihood import FitResult, Likelihood, Segment, fit
from .errors import BagError
from .replay import _prepare_out, _publish, replay

OUTPUTS = ('fit.yaml', 'fitted_config.yaml', 'profiles.png')


class FitError(BagError, ValueError):
    """The fit cannot be made: bad parameter names, nothing to fit to."""


def segments(log: str | os.PathLike, config: cfgmod.EstimatorConfig, mapping: Any, work: Path) -> list[Segment]:
    """The filter's inputs at every step of ``log``, per segment of the replay's timeline."""
    res = replay(log, config, work, mapping=mapping, csv=False, plots=False, keep_table=True)
    tab = res.table
    Y = np.column_stack([tab[f'y_{s}'] for s in config.sensors.names])
    seg = tab['segment'].astype(int)
    return [Segment(Y[seg == k], tab['steer'][seg == k], tab['w'][seg == k], tab['w_free'][seg == k])
            for k in np.unique(seg)]


def run(logs: str | os.PathLike | Sequence[str | os.PathLike], config_path: str | os.PathLike,
        parameters: Sequence[str], out: str | os.PathLike, mapping: Any = None, overwrite: bool = False,
        slice_points: int = 9) -> tuple[FitResult, dict[str, Path]]:
    """The fit of ``parameters`` over ``logs`` (one or several, with the same mapping); the
    outputs written under ``out``."""
    logs = [logs] if isinstance(logs, (str, os.PathLike)) else list(logs)
    if not logs:
        raise FitError('no log to fit to')
    config = cfgmod.load(config_path)
    if config.noise_file is None:
        raise FitError(f'{config_path}: noise.file is not set; fit takes its noise matrices from the configuration '
                       f'(`vehicle-estimator identify` writes them)')
    nonadaptive = _without(config, parameters)
    out = Path(out)
    stage = _prepare_out(out, overwrite)
    try:
        with tempfile.TemporaryDirectory(prefix='read-', dir=stage) as work:
            data = [s for i, log in enumerate(logs)
                    for s in segments(log, nonadaptive, mapping, Path(work) / f'replay{i}')]
        try:
            result = fit(Likelihood(nonadaptive, nonadaptive.load_noise(), data, parameters), slice_points)
        except IdentificationError as exc:
            raise FitError(str(exc)) from None
        report = {'logs': [str(log) for log in logs], 'config': str(config_path), **result.as_dict()}
        _write_yaml(stage / 'fit.yaml', report)
        _write_yaml(stage / 'fitted_config.yaml', fitted_config(config, Path(config_path), result))
        cfgmod.load(stage / 'fitted_config.yaml')            # what the node and the replay will load
        plot_profiles(result, stage / 'profiles.png')
        _publish(stage, out)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return result, {name: out / name for name in OUTPUTS}


def _without(config: cfgmod.EstimatorConfig, parameters: Sequence[str]) -> cfgmod.EstimatorConfig:
    """``config`` with no adapted parameters (the fit's filter holds every parameter fixed)."""
    raw = copy.deepcopy(config.raw)
    raw['adapt'] = {}
    if config.noise_file is not None:
        raw.setdefault('noise', {})['file'] = str(config.noise_file)
    return cfgmod.from_dict(raw, config.source)


def fitted_config(config: cfgmod.EstimatorConfig, path: Path, result: FitResult) -> dict[str, Any]:
    """The configuration file's contents with the fitted values; the fitted parameters are no
    longer adapted, paths made absolute (the file is written elsewhere)."""
    raw = copy.deepcopy(config.raw)
    raw['vehicle'] = {**(raw.get('vehicle') or {}), **{n: float(v) for n, v in zip(result.names, result.values)}}
    adapt = {k: v for k, v in (raw.get('adapt') or {}).items() if k not in result.names}
    raw['adapt'] = adapt
    if config.noise_file is not None:
        raw.setdefault('noise', {})['file'] = str(Path(config.noise_file).resolve())
    return raw


def plot_profiles(result: FitResult, path: Path) -> Path:
    """J - J_min along each parameter through the optimum (points), the Hessian's parabola
    along that axis with the others held (dashed) and the 1/2 and 2 levels (1 and 2 sigma)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    n = len(result.names)
    fig, axes = plt.subplots(1, n, figsize=(3.2 * n, 3.0), squeeze=False)
    H = np.linalg.pinv(result.covariance)
    for i, (ax, name) in enumerate(zip(axes[0], result.names)):
        grid, dj = result.slices.get(name, (np.empty(0), np.empty(0)))
        v, s = result.values[i], result.std[i]      # no slices (slice_points 0): the parabola over 3 sigma
        fine = np.linspace(*((grid.min(), grid.max()) if grid.size else (v - 3 * s, v + 3 * s)), 101)
        ax.plot(fine, 0.5 * H[i, i] * (fine - result.values[i]) ** 2, 'C0--', lw=0.8, label='Hessian')
        ax.plot(grid, dj, 'ko', ms=3, label='J - J_min')
        for level in (0.5, 2.0):
            ax.axhline(level, color='0.6', lw=0.6)
        ax.axvline(result.values[i], color='C3', lw=0.8)
        ax.set_xlabel(name)
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel('negative log-likelihood - min')
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90, metadata={'Software': None})
    plt.close(fig)
    return path


def _write_yaml(path: Path, data: dict[str, Any]) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False, width=120))
    return path
