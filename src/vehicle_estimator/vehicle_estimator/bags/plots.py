"""PNG plots of a replay: states, parameters and tyre loads with 2-sigma bands (and ground truth
where the bag has it), innovations with their 2-sigma bands."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

MAX_POINTS = 5000      # longer runs are thinned (every k-th step) for plotting only
PLOT_FILES = ('states.png', 'parameters.png', 'tyre_loads.png', 'innovations.png')    # what plot_all writes
UNITS = {'u': 'm/s', 'v': 'm/s', 'p': 'rad/s', 'r': 'rad/s', 'roll': 'rad', 'sideslip': 'rad'}


def _thin(n: int) -> slice:
    return slice(None, None, max(1, int(np.ceil(n / MAX_POINTS))))


def _band(ax, t, x, s, label, truth=None, smooth=None):
    ax.fill_between(t, x - 2 * s, x + 2 * s, color='C0', alpha=0.25, lw=0, label='±2σ')
    ax.plot(t, x, color='C0', lw=0.8, label=label)
    if smooth is not None:                 # replay --smooth
        ax.plot(t, smooth, color='C2', lw=0.8, label='smoothed')
    if truth is not None:
        ax.plot(t, truth, color='k', lw=0.8, ls='--', label='truth')


def _moving(u: np.ndarray) -> np.ndarray:
    """Where the speed u is one the replay compares sideslips at (``replay.MOVING_SPEED``)."""
    from .replay import MOVING_SPEED
    return np.abs(u) >= MOVING_SPEED


def _save(fig, path: Path) -> Path:
    # fixed margins in inches instead of tight_layout (which draws every figure twice)
    w, h = fig.get_size_inches()
    gap = 1.05                                   # between two columns: tick labels and y label
    fig.subplots_adjust(left=0.85 / w, right=1 - 0.15 / w, bottom=0.5 / h, top=1 - 0.15 / h, hspace=0.12,
                        wspace=gap / ((w - 1.0 - gap) / 2))
    fig.savefig(path, dpi=90, metadata={'Software': None})
    import matplotlib.pyplot as plt
    plt.close(fig)
    return path


def plot_all(tab: dict[str, np.ndarray], table: Any, out: Path) -> dict[str, Path]:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    sl = _thin(len(tab['t']))
    t = tab['t'][sl]
    paths = {}

    def col(name):
        return tab[name][sl] if name in tab else None

    fig, axes = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    for ax, k in zip(axes.ravel(), ('u', 'v', 'p', 'r', 'roll', 'sideslip')):
        e = table.compared.get(k, k) if f'true_{k}' in tab else k      # the estimate at the truth's point
        truth = col(f'true_{k}')
        if k == 'sideslip' and truth is not None:       # as compared: at standstill a reference's is noise
            truth = np.where(_moving(col('true_u') if 'true_u' in tab else col('u')), truth, np.nan)
        _band(ax, t, col(e), col(f'{e}_std'), e, truth, col(f'{e}_smooth'))
        ax.set_ylabel(f'{k} [{UNITS[k]}]')
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, loc='best')
    for ax in axes[-1]:
        ax.set_xlabel('t [s]')
    paths['plot_states'] = _save(fig, out / PLOT_FILES[0])

    params = list(table.params)
    if params:
        fig, axes = plt.subplots(len(params), 1, figsize=(9, 2.6 * len(params)), sharex=True, squeeze=False)
        for ax, p in zip(axes[:, 0], params):
            _band(ax, t, col(p), col(f'{p}_std'), p, col(f'true_{p}'), col(f'{p}_smooth'))
            ax.set_ylabel(p)
            ax.grid(alpha=0.3)
        axes[0, 0].legend(fontsize=7, loc='best')
        axes[-1, 0].set_xlabel('t [s]')
        paths['plot_parameters'] = _save(fig, out / PLOT_FILES[1])

    fig, axes = plt.subplots(2, 2, figsize=(11, 6), sharex=True)
    for ax, w in zip(axes.ravel(), ('front_left', 'front_right', 'rear_left', 'rear_right')):
        _band(ax, t, col(f'fz_{w}'), col(f'fz_{w}_std'), f'Fz {w}', col(f'true_fz_{w}'))
        ax.set_ylabel(f'Fz {w} [N]')
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, loc='best')
    for ax in axes[-1]:
        ax.set_xlabel('t [s]')
    paths['plot_tyre_loads'] = _save(fig, out / PLOT_FILES[2])

    sensors = list(table.sensors)
    fig, axes = plt.subplots(len(sensors), 1, figsize=(9, 2.2 * len(sensors)), sharex=True, squeeze=False)
    for ax, s in zip(axes[:, 0], sensors):
        x, sd = col(f'innov_{s}'), col(f'innov_{s}_std')
        ax.fill_between(t, -2 * sd, 2 * sd, color='C1', alpha=0.25, lw=0, label='±2σ')
        ax.plot(t, x, color='C1', lw=0.6, label='innovation')
        ax.set_ylabel(s)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, loc='best')
    axes[-1, 0].set_xlabel('t [s]')
    paths['plot_innovations'] = _save(fig, out / PLOT_FILES[3])
    return paths
