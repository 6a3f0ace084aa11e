"""``vehicle-estimator reproduce --out DIR``: every experiment of Sec. 4, figures and a report."""
from __future__ import annotations

import json
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from ..filters import EKFOptions
from . import experiments as ex
from .design import Design, NoiseDesign, identify_noise
from .exact_model import parameter_bias

#: the sensor-noise seeds of the exact-model runs (16: the mean of h is known to about 2 %)
EXACT_SEEDS = tuple(range(100, 116))

PAPER_TABLE2 = {  # Table 2 of the paper: nominal 0.5, nominal 0.05, identified
    'u': (.1252, .1189, .1180), 'v': (.0440, .0333, .0461), 'p': (.0510, .0274, .0447),
    'r': (.0336, .0184, .0241), 'roll': (.0060, .0029, .0044), 'ax_front': (.2814, .0813, .0827),
    'ay_front': (.8295, .7401, .7863), 'ax_rear': (.2842, .0795, .0811), 'ay_rear': (.8539, .4884, .7628),
}
UNITS = {'u': 'm/s', 'v': 'm/s', 'p': 'rad/s', 'r': 'rad/s', 'roll': 'rad', 'h': 'm', 'b': 'm', 'm': 'kg',
         'Ixx': 'kg m²', 'Izz': 'kg m²', 'C_alpha': 'N/rad'}


def _plt():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def lengths(design: Design) -> tuple[float | None, float]:
    """The run lengths of the adaptive experiments: the paper's (the scenario's own, None) and
    ``design.long_run``."""
    return None, design.long_run


def run_all(design: Design | None = None, seeds: bool = True, exact: bool = True) -> dict[str, Any]:
    """All experiments; ``seeds``: also repeat the adaptive ones over ``design.repeat_seeds``;
    ``exact``: the parameter bias on exact-model data, with this design's propagation and the
    paper's (``exact_model.parameter_bias``)."""
    design = design or Design()
    t0 = time.process_time()
    nd = identify_noise(design, ex.parameter_sets())
    out: dict[str, Any] = {'design': design, 'noise': nd}
    out['non_adaptive'] = na = ex.non_adaptive(nd, design.test_seed)
    out['c_alpha'] = ex.c_alpha(nd, na)
    out['cog'], out['nominal'], out['multi'] = {}, {}, {}
    for length in lengths(design):
        case, results = ex.cog_identification(nd, design.test_seed, length)
        out['cog'][case.duration] = (case, results)
        out['nominal'][case.duration] = ex.nominal_matrices(nd, case)
        mcase, mres = ex.multi_parameter(nd, design.test_seed, length)
        out['multi'][mcase.duration] = (mcase, mres)
    if seeds:
        rep: dict[str, Any] = {'cog': {}, 'table2': {}, 'multi': {}, 'non_adaptive': [], 'c_alpha': []}
        for s in design.repeat_seeds:
            for length in lengths(design):
                case = ex.Case.make('cog_identification', s, design.T, length)
                cog = ex.cog_run(nd, case, design.lambda_default, ex.FOUR_ACCELEROMETERS)
                rep['cog'].setdefault(case.duration, []).append(cog.summary)
                rep['table2'].setdefault(case.duration, []).append(cog.rms)
                mcase, mres = ex.multi_parameter(nd, s, length)
                rep['multi'].setdefault(mcase.duration, []).append(mres[0].summary)
            nas = ex.non_adaptive(nd, s)
            rep['non_adaptive'].append(nas.rms)
            ca = ex.c_alpha(nd, nas)
            rep['c_alpha'].append({'rms_v_adapted': ca.rms_v_adapted, 'rms_v_fixed': ca.rms_v_fixed})
        out['repeats'] = rep
    if exact:
        printed = EKFOptions(T=design.T, discretisation='euler', inputs='held')
        out['exact'] = parameter_bias([design.options(), printed], EXACT_SEEDS, design.long_run)
    out['cpu_seconds'] = time.process_time() - t0
    return out


def _within(summary: dict[str, dict[str, float]], limits: dict[str, float]) -> bool:
    return all(abs(summary[k]['rel_error']) <= lim for k, lim in limits.items())


def _errors(summary: dict[str, dict[str, float]], names) -> str:
    return ', '.join(f'{k} {100 * summary[k]["rel_error"]:+.1f} %' for k in names)


def claims(res: dict[str, Any]) -> list[tuple[str, bool, str]]:
    """The paper's claims as measured here: (claim, holds, measured figures), the adaptive ones
    for each run length (the paper's 10 s and the design's long run)."""
    na, ca = res['non_adaptive'], res['c_alpha']
    out = []
    e, lin = na.rms['ekf'], na.rms['linear']
    ok = all(e[k] < lin[k] for k in ('v', 'r', 's2'))
    out.append(('§4.2 EKF beats the linear KF in v, r and s2 (RMS)', ok,
                ', '.join(f'{k}: {e[k]:.4f} vs {lin[k]:.4f}' for k in ('v', 'r', 's2'))))
    red = 1 - ca.rms_v_adapted / ca.rms_v_fixed
    out.append(('§4.3 adapting C_alpha lowers RMS v by >= 30 %', red >= 0.3,
                f'{ca.rms_v_fixed:.4f} -> {ca.rms_v_adapted:.4f} m/s ({100 * red:.0f} %)'))
    for T_run, (case, cog) in res['cog'].items():
        run = f'{T_run:.0f} s'
        ok = all(_within(r.summary, {'h': 0.1, 'b': 0.1}) for r in cog)
        worst = max(cog, key=lambda r: max(abs(r.summary[k]['rel_error']) for k in ('h', 'b')))
        out.append((f'§4.4 h and b within 10 % for every lambda (with and without roll-rate sensor), {run}', ok,
                    f'worst: λ = {worst.lam}, {len(worst.sensors)} sensors: {_errors(worst.summary, ("h", "b"))} '
                    f'(final: mean of the last second; truth h {case.eta("h"):.3f}, b {case.eta("b"):.3f} m)'))
        acc = [r for r in cog if r.sensors == ex.FOUR_ACCELEROMETERS]
        err = [max(abs(r.summary[k]['rel_error']) for k in ('h', 'b')) for r in acc]
        std = [r.summary['h']['final_std'] for r in acc]
        if T_run < res['design'].long_run:      # the speed shows while adapting; settled, only the noise
            out.append((f'§4.4 larger lambda adapts faster and noisier (4 accelerometers, {run}: the larger of the '
                        'h, b errors at the end falls and the std of h rises with lambda)',
                        bool(np.all(np.diff(err) < 0) and np.all(np.diff(std) > 0)),
                        ', '.join(f'λ={r.lam}: error {100 * x:.1f} %, σ_h {s:.3f} m' for r, x, s in zip(acc, err, std))))
        nom = res['nominal'][T_run]
        ok = all(_within(nom[k].summary, {'h': 0.1, 'b': 0.1}) for k in nom if k.startswith('nominal'))
        out.append((f'§4.5 nominal matrices bring h and b within 10 %, {run}', ok,
                    '; '.join(f'{k}: {_errors(nom[k].summary, ("h", "b"))}' for k in nom)))
        multi = res['multi'][T_run][1][0].summary
        lim = {'m': 0.1, 'b': 0.1, 'Ixx': 0.2, 'Izz': 0.2}
        out.append((f'§4.6 m, b within 10 %, Ixx, Izz within 20 % from [100, 100, 100, 0.5], {run}',
                    _within(multi, lim), _errors(multi, lim)))
        ident = nom['identified'].rms
        paper = {k: v[2] for k, v in PAPER_TABLE2.items()}
        out.append((f"Table 2: identified-matrix RMS state errors no worse than the paper's, {run}",
                    all(ident[k] <= paper[k] for k in ex.STATE_KEYS),
                    ', '.join(f'{k} {ident[k]:.4f} ({paper[k]:.4f})' for k in ex.STATE_KEYS)))
    for b in res.get('exact', ()):
        out.append((f'Exact-model data, {b.propagation}: h and b within 5 % (mean of {len(b.final["h"])} noise seeds, '
                    f'{res["design"].long_run:.0f} s)', all(abs(b.mean_error(k)) <= 0.05 for k in b.final),
                    ', '.join(f'{k} {100 * b.mean_error(k):+.1f} % (spread {100 * np.std(b.final[k]) / b.truth[k]:.1f} %)'
                              for k in b.final)))
    return out


# -- figures --------------------------------------------------------------------------------
def _band(ax, t, x, s, color, label):
    ax.plot(t, x, color=color, label=label)
    ax.fill_between(t, x - 2 * s, x + 2 * s, color=color, alpha=0.15, linewidth=0)


def figures(res: dict[str, Any], out: Path) -> list[Path]:
    """Figs. 2-7 of the paper, as measured here, as PNG files in ``out``."""
    plt = _plt()
    paths = []
    for name, draw in (('fig2_noise_identification_inputs.png', _fig2_inputs),
                       ('fig3_non_adaptive.png', _fig3_non_adaptive), ('fig4_c_alpha.png', _fig4_c_alpha),
                       ('fig5_cog.png', _fig5_cog), ('fig6_nominal.png', _fig6_nominal),
                       ('fig7_multi.png', _fig7_multi)):
        fig = draw(plt, res)
        p = out / name
        fig.tight_layout()
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


def _fig2_inputs(plt, res: dict[str, Any]):
    """Fig. 2: the inputs of the noise-identification run."""
    ref = res['noise'].reference
    t = np.arange(ref.N) * ref.T
    fig, axs = plt.subplots(3, 1, figsize=(8, 6), sharex=True)
    idsim = ex.simulate('noise_identification', res['design'].identification_seed, T=res['design'].T)
    axs[0].plot(t, np.degrees(ref.inputs[:, 0]))
    axs[0].set_ylabel('steer δ (deg)')
    axs[1].plot(t, idsim.inputs['throttle'])
    axs[1].set_ylabel('throttle (-)')
    axs[2].plot(t, ref.inputs[:, 1])
    axs[2].set_ylabel('front wheel speed w (m/s)')
    axs[2].set_xlabel('time (s)')
    axs[0].set_title('Fig. 2: inputs of the noise-identification run')
    return fig


def _fig3_non_adaptive(plt, res: dict[str, Any]):
    """Fig. 3: the non-adaptive observers (EKF, linear KF, the EKF's model in open loop) on the
    step steer: states, s2, tyre loads."""
    na = res['non_adaptive']
    c = na.case
    tt = na.ekf.t
    fig, axs = plt.subplots(4, 2, figsize=(11, 10), sharex=True)
    panels = [('v', 'v (m/s)'), ('r', 'r (rad/s)'), ('p', 'p (rad/s)'), ('roll', 'roll angle (rad)')]
    for ax, (k, lab) in zip(axs.flat, panels):
        ax.plot(tt, c.truth(k), 'k', label='source')
        ax.plot(tt, na.linear.state(k), 'tab:orange', label='linear KF')
        ax.plot(tt, na.ekf.state(k), 'tab:blue', label='EKF')
        ax.plot(tt, na.open_loop.state(k), 'tab:blue', ls=':', label='EKF model, open loop')
        ax.set_ylabel(lab)
    ax = axs.flat[4]
    i2 = na.ekf.sensor_names.index('ay_front')
    ax.plot(tt, c.sensor_true('ay_front'), 'k', label='source (noise-free)')
    ax.plot(tt, na.linear.y[:, i2], 'tab:orange')
    ax.plot(tt, na.ekf.y_post[:, i2], 'tab:blue')
    ax.plot(tt, na.open_loop.y_post[:, i2], 'tab:blue', ls=':')
    ax.set_ylabel('s2 = ay_front (m/s²)')
    for ax, (w, lab) in zip(axs.flat[5:7], [(('fl', 'fr'), 'front'), (('rl', 'rr'), 'rear')]):
        for j, wh in enumerate(w):
            ix = ('fl', 'fr', 'rl', 'rr').index(wh)
            ax.plot(tt, c.truth(f'Fz_{wh}'), 'k', ls='-' if j == 0 else '--')
            ax.plot(tt, na.ekf.Fz[:, ix], 'tab:blue', ls='-' if j == 0 else '--')
            ax.plot(tt, na.open_loop.Fz[:, ix], 'tab:blue', ls=':')
        ax.set_ylabel(f'Fz {lab} left (—), right (--) (N)')
    ax = axs.flat[7]
    ax.plot(tt, c.truth('u'), 'k')
    ax.plot(tt, na.ekf.state('u'), 'tab:blue')
    ax.plot(tt, na.open_loop.state('u'), 'tab:blue', ls=':')
    ax.set_ylabel('u (m/s)')
    for ax in axs[-1]:
        ax.set_xlabel('time (s)')
    axs[0, 0].legend(fontsize=8)
    fig.suptitle('Fig. 3: non-adaptive observers, 4° step steer at 18 m/s')
    return fig


def _fig4_c_alpha(plt, res: dict[str, Any]):
    """Fig. 4: C_alpha adapted on the step steer, and v with C_alpha fixed and adapted."""
    na = res['non_adaptive']
    c = na.case
    tt = na.ekf.t
    ca = res['c_alpha']
    fig, axs = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    _band(axs[0], tt, ca.ekf.state('C_alpha') / 1000, ca.ekf.std('C_alpha') / 1000, 'tab:blue', 'EKF ±2σ')
    axs[0].axhline(ca.summary['C_alpha']['truth'] / 1000, color='k', ls='--', label='source (static load)')
    axs[0].set_ylabel('C_α (kN/rad)')
    axs[0].legend(fontsize=8)
    axs[1].plot(tt, c.truth('v'), 'k', label='source')
    axs[1].plot(tt, na.ekf.state('v'), 'tab:blue', ls=':', label='EKF, C_α fixed')
    axs[1].plot(tt, ca.ekf.state('v'), 'tab:blue', label='EKF, C_α adapted')
    axs[1].set_ylabel('v (m/s)')
    axs[1].set_xlabel('time (s)')
    axs[1].legend(fontsize=8)
    axs[0].set_title(f'Fig. 4: C_α adaptation (λ = {res["design"].lambda_default})')
    return fig


def _fig5_cog(plt, res: dict[str, Any]):
    """Fig. 5: h and b identified over the design's long run for every lambda, with and
    without the roll-rate gyro; p at the start and the end of the run."""
    long = res['design'].long_run
    case, cog = res['cog'][long]
    fig, axs = plt.subplots(3, 2, figsize=(11, 9))
    colors = dict(zip(res['design'].lambdas, ('tab:blue', 'tab:orange', 'tab:green', 'tab:red')))
    for col, sensors in enumerate((ex.FOUR_ACCELEROMETERS, ex.WITH_ROLL)):
        for r in (x for x in cog if x.sensors == sensors):
            for row, k in enumerate(('h', 'b')):
                if r.lam == res['design'].lambda_default:
                    _band(axs[row, col], r.ekf.t, r.ekf.state(k), r.ekf.std(k), colors[r.lam], f'λ = {r.lam} ±2σ')
                else:
                    axs[row, col].plot(r.ekf.t, r.ekf.state(k), color=colors[r.lam], lw=0.8, label=f'λ = {r.lam}')
        for row, k in enumerate(('h', 'b')):
            axs[row, col].axhline(case.eta(k), color='k', ls='--', label='truth')
            axs[row, col].axvline(10.0, color='grey', lw=0.8, ls=':')
            axs[row, col].set_ylabel(f'{k} ({UNITS[k]})')
        axs[0, col].set_title('4 accelerometers' + (' + roll-rate gyro' if col else ''))
    axs[0, 0].legend(fontsize=8)
    r_lam = next(x for x in cog if x.sensors == ex.WITH_ROLL and x.lam == res['design'].lambda_default)
    tc = r_lam.ekf.t
    for col, sl in enumerate((tc <= 2.0, tc >= tc[-1] - 2.0)):
        axs[2, col].plot(tc[sl], case.truth('p')[sl], 'k', label='source')
        axs[2, col].plot(tc[sl], r_lam.ekf.state('p')[sl], 'tab:green', label=f'EKF λ = {r_lam.lam}, with roll gyro')
        axs[2, col].set_ylabel('p (rad/s)')
        axs[2, col].set_xlabel('time (s)')
    axs[2, 0].legend(fontsize=8)
    fig.suptitle(f'Fig. 5: CoG identification, η_a = [h, b] from [0.7, 0.2], {long:.0f} s (the paper: 10 s, dotted)')
    return fig


def _fig6_nominal(plt, res: dict[str, Any]):
    """Fig. 6: h and b with the nominal (lambda_mod) and the identified matrices."""
    long = res['design'].long_run
    case, _ = res['cog'][long]
    nom = res['nominal'][long]
    fig, axs = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for (label, r), col in zip(nom.items(), ('tab:orange', 'tab:green', 'tab:blue')):
        for row, k in enumerate(('h', 'b')):
            _band(axs[row], r.ekf.t, r.ekf.state(k), r.ekf.std(k), col, label)
    for row, k in enumerate(('h', 'b')):
        axs[row].axhline(case.eta(k), color='k', ls='--', label='truth')
        axs[row].set_ylabel(f'{k} ({UNITS[k]})')
    axs[1].set_xlabel('time (s)')
    axs[0].legend(fontsize=8)
    axs[0].set_title('Fig. 6: nominal (λ_mod) vs identified Q, R, S; four accelerometers')
    return fig


def _fig7_multi(plt, res: dict[str, Any]):
    """Fig. 7: m, Ixx, Izz and b identified together (Sec. 4.6)."""
    long = res['design'].long_run
    mcase, multi = res['multi'][long]
    fig, axs = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    for ax, k in zip(axs.flat, ex.MULTI_START):
        for mr, col in zip(multi, ('tab:blue', 'tab:orange', 'tab:green')):
            _band(ax, mr.ekf.t, mr.ekf.state(k), mr.ekf.std(k), col, mr.label)
        ax.axhline(mcase.eta(k), color='k', ls='--', label='truth')
        ax.set_ylabel(f'{k} ({UNITS[k]})')
        ax.set_ylim(0, 2.5 * mcase.eta(k))
    for ax in axs[-1]:
        ax.set_xlabel('time (s)')
    axs[0, 0].legend(fontsize=8)
    fig.suptitle(f'Fig. 7: multi-parameter identification from [100, 100, 100, 0.5], {long:.0f} s; '
                 '4 accelerometers + 2 gyros')
    return fig


# -- report ---------------------------------------------------------------------------------
def _fmt(x: float) -> str:
    return '∞' if not np.isfinite(x) else f'{x:.4g}'


def report(res: dict[str, Any], out: Path, figs: list[Path]) -> Path:
    """``report.md`` in ``out``: the claims, the tables of Sec. 4 and the figures ``figs``."""
    lines = (_report_claims(res) + _report_non_adaptive(res) + _report_c_alpha(res) + _report_cog(res)
             + _report_nominal(res) + _report_multi(res) + _report_exact(res) + _report_repeats(res))
    lines += ['', '## Figures', ''] + [f'![{p.stem}]({p.name})' for p in figs]
    lines += ['', '## Identified matrices', '', 'Written to `noise/` beside this report (YAML with state and sensor names).']
    path = out / 'report.md'
    path.write_text('\n'.join(lines) + '\n')
    return path


def _report_claims(res: dict[str, Any]) -> list[str]:
    """The report's head (the design) and the claims, with those of the filter as printed where
    ``res`` has them."""
    d = res['design']
    lines = ['# Reproduction of Sec. 4', '',
             f'Generated by `vehicle-estimator reproduce`. Identification seed {d.identification_seed}, test seed '
             f'{d.test_seed}, repeats over seeds {list(d.repeat_seeds)}, T = {d.T} s, propagation '
             f'{d.discretisation}/{d.inputs}. CPU time {res["cpu_seconds"]:.1f} s. Design: `{json.dumps(asdict(d))}`.',
             '', '## Claims', '']
    ours = claims(res)
    printed = claims(res['as_printed']) if 'as_printed' in res else []
    if printed:
        lines += ['"As printed": the same design with the paper\'s propagation, the Euler step (21) with the inputs '
                  'held from the start of the sample (its matrices identified with that propagation).', '',
                  '| claim | holds | measured | as printed: holds | as printed: measured |', '|---|---|---|---|---|']
    else:
        lines += ['| claim | holds | measured |', '|---|---|---|']
    yes = lambda ok: 'yes' if ok else '**no**'  # noqa: E731
    for i, (text, ok, meas) in enumerate(ours):
        extra = f' {yes(printed[i][1])} | {printed[i][2]} |' if i < len(printed) and printed[i][0] == text else \
            (' – | – |' if printed else '')
        lines.append(f'| {text} | {yes(ok)} | {meas} |{extra}')
    return lines


def _report_non_adaptive(res: dict[str, Any]) -> list[str]:
    """Sec. 4.2: RMS errors of the non-adaptive observers on the step steer."""
    na = res['non_adaptive']
    lines = ['', '## §4.2 Non-adaptive observers (RMS errors, step steer)', '',
             '| filter | v (m/s) | r (rad/s) | p (rad/s) | roll (rad) | s2 (m/s²) | Fz (N) |', '|---|---|---|---|---|---|---|']
    for k, r in na.rms.items():
        lines.append(f'| {k} | ' + ' | '.join(_fmt(r.get(c, np.nan)) if c in r else '–'
                                              for c in ('v', 'r', 'p', 'roll', 's2', 'Fz')) + ' |')
    return lines


def _report_c_alpha(res: dict[str, Any]) -> list[str]:
    """Sec. 4.3: the adapted C_alpha and RMS v with C_alpha fixed and adapted."""
    ca = res['c_alpha']
    s = ca.summary['C_alpha']
    return ['', '## §4.3 C_alpha adaptation', '',
            f'C_α ends at {s["final"]:.0f} ± {2 * s["final_std"]:.0f} N/rad (2σ); the source tyre\'s cornering stiffness '
            f'at static load is {s["truth"]:.0f} N/rad (the source tyre is load dependent, so the value that best '
            f'explains the turn differs). RMS v: {ca.rms_v_fixed:.4f} m/s fixed, {ca.rms_v_adapted:.4f} m/s adapted.']


def _report_cog(res: dict[str, Any]) -> list[str]:
    """Sec. 4.4: h and b at the end of each CoG run (run length, sensors, lambda)."""
    lines = ['', '## §4.4 CoG identification', '',
             '| run | sensors | λ | h final ± 2σ (m) | h error | b final ± 2σ (m) | b error | settling h, b (s) |',
             '|---|---|---|---|---|---|---|---|']
    for T_run, (case, cog) in res['cog'].items():
        for r in cog:
            h, b = r.summary['h'], r.summary['b']
            lines.append(f'| {T_run:.0f} s | {"4 acc" if len(r.sensors) == 4 else "4 acc + roll"} | {r.lam} | '
                         f'{h["final"]:.3f} ± {2 * h["final_std"]:.3f} | {100 * h["rel_error"]:+.1f} % | '
                         f'{b["final"]:.3f} ± {2 * b["final_std"]:.3f} | {100 * b["rel_error"]:+.1f} % | '
                         f'{_fmt(h["settling_time"])}, {_fmt(b["settling_time"])} |')
    lines.append(f'\nTruth in the observer\'s parametrisation: h = {case.eta("h"):.3f} m (the source\'s CoG height '
                 f'above ground less the observer\'s h0 = 0.3 m), b = {case.eta("b"):.3f} m.')
    return lines


def _report_nominal(res: dict[str, Any]) -> list[str]:
    """Sec. 4.5, Table 2: RMS errors with the nominal and the identified matrices, per run
    length, beside the paper's; the final h and b."""
    lines = []
    for T_run, nom in res['nominal'].items():
        lines += ['', f'## §4.5 Table 2: RMS errors during adaptation, {T_run:.0f} s (ours / paper)', '',
                  '| state/sensor | ' + ' | '.join(nom) + ' |', '|---|' + '---|' * len(nom)]
        for k in PAPER_TABLE2:
            lines.append(f'| {k} | ' + ' | '.join(f'{r.rms[k]:.4f} / {PAPER_TABLE2[k][i]:.4f}'
                                                  for i, r in enumerate(nom.values())) + ' |')
        lines += ['', 'Final parameters: ' + '; '.join(
            f'{k}: h {r.summary["h"]["final"]:.3f}, b {r.summary["b"]["final"]:.3f}' for k, r in nom.items())]
    return lines


def _report_multi(res: dict[str, Any]) -> list[str]:
    """Sec. 4.6: the final m, Ixx, Izz, b of each multi-parameter run, and the resets."""
    lines = ['', '## §4.6 Multi-parameter identification', '',
             '| run | matrices | ' + ' | '.join(f'{k} final (error)' for k in ex.MULTI_START) + ' | resets |',
             '|---|---|' + '---|' * (len(ex.MULTI_START) + 1)]
    for T_run, (mcase, multi) in res['multi'].items():
        for mr in multi:
            lines.append(f'| {T_run:.0f} s | {mr.label} | ' + ' | '.join(
                f'{mr.summary[k]["final"]:.4g} ({100 * mr.summary[k]["rel_error"]:+.0f} %)' for k in ex.MULTI_START)
                + f' | {mr.events} |')
    lines.append('\nTruth: ' + ', '.join(f'{k} = {mcase.eta(k):.4g}' for k in ex.MULTI_START))
    return lines


def _report_exact(res: dict[str, Any]) -> list[str]:
    """The parameter bias on exact-model data, per propagation (where ``res`` has it)."""
    if 'exact' not in res:
        return []
    lines = ['', f'## Exact-model data ({res["design"].long_run:.0f} s, 4 accelerometers, drift 0.05 per minute)', '',
             'The observer model itself integrated in continuous time (DOP853) with the inputs of the '
             'cog_identification run, sensor noise 1.6 m/s²; each filter with matrices identified on exact-model '
             'data with its own propagation. Mean over the noise seeds (its spread; the filter\'s own 1σ):', '',
             '| propagation | h error | b error |', '|---|---|---|']
    for b in res['exact']:
        lines.append(f'| {b.propagation} | ' + ' | '.join(
            f'{100 * b.mean_error(k):+.1f} % (± {100 * np.std(b.final[k]) / b.truth[k]:.1f} %; '
            f'σ {100 * np.mean(b.final_std[k]) / b.truth[k]:.1f} %)' for k in ('h', 'b')) + ' |')
    return lines


def _report_repeats(res: dict[str, Any]) -> list[str]:
    """Means and spreads over the repeat seeds (where ``res`` has them)."""
    if 'repeats' not in res:
        return []
    rep = res['repeats']
    lines = ['', '## Repeats over seeds (mean ± standard deviation)', '']
    for key, label, names in (('cog', 'CoG, λ = 0.2, 4 acc', ('h', 'b')), ('multi', 'multi-parameter', tuple(ex.MULTI_START))):
        for T_run, runs in rep[key].items():
            for n in names:
                errs = np.array([r[n]['rel_error'] for r in runs]) * 100
                lines.append(f'- {label}, {T_run:.0f} s, {n}: final error {errs.mean():+.1f} ± {errs.std():.1f} % '
                             f'(worst {errs[np.argmax(np.abs(errs))]:+.1f} %)')
    lines += _report_table2_repeats(rep.get('table2', {}))
    for k in ('v', 'r', 's2'):
        e = np.array([r['ekf'][k] for r in rep['non_adaptive']])
        lin = np.array([r['linear'][k] for r in rep['non_adaptive']])
        lines.append(f'- step steer RMS {k}: EKF {e.mean():.4f} ± {e.std():.4f}, linear {lin.mean():.4f} ± {lin.std():.4f}')
    red = np.array([1 - r['rms_v_adapted'] / r['rms_v_fixed'] for r in rep['c_alpha']]) * 100
    lines.append(f'- C_α adaptation: RMS v reduction {red.mean():.0f} ± {red.std():.0f} %')
    return lines


def _report_table2_repeats(table2: dict[float, list[dict[str, float]]]) -> list[str]:
    """Table 2's state RMS (identified matrices) over the seeds: one seed's figure is one noise
    realisation, as the paper's is; the median and the count at or below the paper's say more."""
    lines = []
    for T_run, runs in table2.items():
        parts = []
        for k in ex.STATE_KEYS:
            v = np.array([r[k] for r in runs])
            below = int(np.sum(v <= PAPER_TABLE2[k][2]))
            parts.append(f'{k} {np.median(v):.4f} ({v.min():.4f}-{v.max():.4f}; {below}/{len(v)} ≤ {PAPER_TABLE2[k][2]:.4f})')
        lines.append(f'- Table 2, {T_run:.0f} s, state RMS median (range; seeds at or below the paper\'s): '
                     + ', '.join(parts))
    return lines


def save_noise(res: dict[str, Any], out: str | Path, subdir: str = 'noise') -> list[Path]:
    """The identified matrices as YAML: ``ekf.yaml``, ``linear.yaml`` and one file per
    parameter set and lambda, ``ekf_<names>_lambda<lambda>.yaml``."""
    nd: NoiseDesign = res['noise']
    d = Path(out) / subdir
    paths = [nd.ekf.save(d / 'ekf.yaml'), nd.linear.save(d / 'linear.yaml')]
    for (names, lam), nm in nd.adaptive.items():
        if names:
            paths.append(nm.save(d / f'ekf_{"_".join(names)}_lambda{lam}.yaml'))
    return paths


def main(out: str | Path, seeds: bool = True) -> Path:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    res = run_all(seeds=seeds)
    res['as_printed'] = run_all(Design(discretisation='euler', inputs='held'), seeds=False, exact=False)
    save_noise(res, out)
    figs = figures(res, out)
    path = report(res, out, figs)
    for text, ok, meas in claims(res):
        print(f'[{"holds" if ok else "FAILS"}] {text}: {meas}')
    print(f'report: {path}')
    return path
