"""PNG plots of a simulation result (matplotlib, Agg backend, imported lazily)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .sim import SimResult

WHEELS = ('fl', 'fr', 'rl', 'rr')


def _figure(nrows, ncols, title):
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(nrows, ncols, figsize=(4.6 * ncols, 2.3 * nrows), sharex=True, squeeze=False)
    fig.suptitle(title)
    return plt, fig, axes


def plot_result(res: SimResult, out_dir: str | Path, stem: str | None = None) -> list[Path]:
    """Write inputs, states, sensors and tyre plots; returns the PNG paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stem = stem or f'{res.scenario}_seed{res.seed}'
    t, tr = res.t, res.truth
    paths = []

    plt, fig, ax = _figure(2, 2, f'{res.scenario} (seed {res.seed}): inputs')
    ax[0, 0].plot(t, np.degrees(res.inputs['steer']))
    ax[0, 0].set_ylabel('steer (deg, +left)')
    ax[0, 1].plot(t, res.inputs['throttle'])
    ax[0, 1].set_ylabel('throttle (-)')
    ax[1, 0].plot(t, res.inputs['drive_torque'], label='actual')
    ax[1, 0].plot(t, res.inputs['drive_torque_demand'], '--', label='demand')
    ax[1, 0].set_ylabel('drive torque (N m)')
    ax[1, 0].legend(fontsize=7)
    for w in WHEELS:
        ax[1, 1].plot(t, tr[f'wheel_speed_{w}'], label=w)
    ax[1, 1].plot(t, tr['u'], 'k--', lw=0.8, label='u')
    ax[1, 1].set_ylabel('wheel speed (m/s)')
    ax[1, 1].legend(fontsize=7, ncol=5)
    paths.append(_save(plt, fig, ax, out_dir / f'{stem}_inputs.png'))

    plt, fig, ax = _figure(4, 2, f'{res.scenario} (seed {res.seed}): true states')
    rows = [('u', 'u at O (m/s)', 1), ('v', 'v at O (m/s)', 1), ('r', 'yaw rate r (rad/s)', 1),
            ('p', 'roll rate p (rad/s)', 1), ('roll', 'roll (deg, +right down)', 180 / np.pi),
            ('sideslip', 'sideslip CoG (deg)', 180 / np.pi), ('pitch', 'pitch (deg, +nose down)', 180 / np.pi),
            ('heave', 'heave (mm, +up)', 1000.0)]
    for k, (name, label, s) in enumerate(rows):
        a = ax[k // 2, k % 2]
        a.plot(t, tr[name] * s)
        a.set_ylabel(label, fontsize=8)
    paths.append(_save(plt, fig, ax, out_dir / f'{stem}_states.png'))

    plt, fig, ax = _figure(3, 2, f'{res.scenario} (seed {res.seed}): sensors (noisy, clean)')
    for k, name in enumerate(('ax_front', 'ay_front', 'ax_rear', 'ay_rear', 'roll_rate', 'yaw_rate')):
        a = ax[k // 2, k % 2]
        a.plot(t, res.sensors[name], lw=0.6, alpha=0.6)
        a.plot(t, res.sensors_clean[name], 'k', lw=1.0)
        a.set_ylabel(name, fontsize=8)
    paths.append(_save(plt, fig, ax, out_dir / f'{stem}_sensors.png'))

    plt, fig, ax = _figure(3, 2, f'{res.scenario} (seed {res.seed}): tyres')
    for w in WHEELS:
        ax[0, 0].plot(t, tr[f'Fz_{w}'], label=w)
        ax[0, 1].plot(t, tr[f'Fy_{w}'], label=w)
        ax[1, 0].plot(t, tr[f'Fx_{w}'], label=w)
        ax[1, 1].plot(t, np.degrees(tr[f'alpha_{w}']), label=w)
        ax[2, 0].plot(t, tr[f'kappa_{w}'], label=w)
        ax[2, 1].plot(t, np.degrees(tr[f'camber_{w}']), label=w)
    for a, lab in zip(ax.flat, ('Fz (N)', 'Fy tyre (N)', 'Fx tyre (N)', 'slip angle (deg)', 'slip ratio (-)',
                                'camber ISO (deg)')):
        a.set_ylabel(lab, fontsize=8)
    ax[0, 0].legend(fontsize=7, ncol=4)
    paths.append(_save(plt, fig, ax, out_dir / f'{stem}_tyres.png'))

    varying = [k for k, v in res.eta_true.items() if np.ptp(v) > 0]
    if varying:
        plt, fig, ax = _figure(len(varying), 1, f'{res.scenario} (seed {res.seed}): perturbed parameters')
        for a, k in zip(ax[:, 0], varying):
            a.plot(t, res.eta_true[k])
            a.set_ylabel(k)
        paths.append(_save(plt, fig, ax, out_dir / f'{stem}_parameters.png'))
    return paths


def _save(plt, fig, ax, path: Path) -> Path:
    for a in ax[-1]:
        a.set_xlabel('t (s)')
    for a in ax.flat:
        a.grid(True, lw=0.3)
        a.tick_params(labelsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
