"""The dashboard's plots as one self-contained HTML file (BokehJS inline: opens offline).

For the replay (``vehicle-estimator replay``) and any other offline tool::

    from vehicle_estimator.monitor.report import write_html, series_from_messages
    write_html(series_from_messages(pairs), 'out/run/report.html', title='replay of bags/x')

where ``pairs`` yields ``(topic, message_dict)`` in stamp order (the dicts of
``vehicle_estimator.interface``: estimator outputs, and the bag's inputs and ground truth when
present), or directly with plain arrays::

    write_html({
        'parameters': {'b': {'t': t, 'value': b, 'std': b_std,           # s, SI units
                             'lower': 0.05, 'upper': 2.4}, ...},          # bounds: optional
        'truth': {'b': 1.1},                                             # true parameter values
        'parameters_truth': {'b': {'t': t, 'value': b_true}},           # ... or their time series
        'states': {'v': {'t': t, 'value': v, 'std': v_std}, ...},        # u v p r roll sideslip
        'states_truth': {'v': {'t': t_gt, 'value': v_gt}, ...},
        'tyre_loads': {'front_left': {'t': t, 'value': fz, 'std': fz_std}, ...},
        'tyre_loads_truth': {'front_left': {'t': t_gt, 'value': fz_gt}, ...},
        'innovations': {'ay_front': {'t': t, 'innovation': i, 'std': s}, ...},
        'nis': {'t': t, 'nis': nis, 'dof': dof},
        'inputs': {'steer': {'t': t_in, 'value': steer_rad}, 'lateral_accel': {'t': t_in, 'value': ay}},
    }, 'report.html')

Every group and every series is optional; arrays are anything ``numpy.asarray`` takes. Series
longer than ``max_points`` are decimated (every k-th point). The verdict table at the top is
``series['verdicts']`` / ``series['verdict_reasons']`` when given (``series_from_messages``
fills them exactly as the live monitor computes them), otherwise computed here with
:func:`.rules.verdict_history` from the parameter arrays and the ``inputs`` (steer,
lateral_accel; optional ``longitudinal_accel`` and ``speed``).
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from html import escape
from pathlib import Path
from typing import Any

import numpy as np

from .model import series_from_messages
from .plots import PlotSet, decimate, series_tables
from .rules import verdict_history
from .settings import MonitorSettings

__all__ = ['write_html', 'series_from_messages', 'verdicts_of']


def _pair(group: Mapping[str, Any], name: str):
    s = group.get(name)
    if not s or 't' not in s:
        return None
    return (np.asarray(s['t'], dtype=float), np.asarray(s['value'], dtype=float))


def verdicts_of(series: Mapping[str, Any], settings: MonitorSettings | None = None) -> dict[str, tuple[str, str]]:
    """``{parameter: (verdict, reason)}`` at the end of the arrays (the live rule, with hysteresis)."""
    settings = settings or MonitorSettings()
    if series.get('verdicts'):
        reasons = series.get('verdict_reasons') or {}
        return {k: (v, reasons.get(k, '')) for k, v in series['verdicts'].items()}
    inputs = series.get('inputs') or {}
    pairs = {'lateral': _pair(inputs, 'lateral_accel'), 'steer': _pair(inputs, 'steer'),
             'longitudinal': _pair(inputs, 'longitudinal_accel'), 'speed': _pair(inputs, 'speed')}
    pairs = {k: v for k, v in pairs.items() if v is not None}
    out = {}
    for name, s in (series.get('parameters') or {}).items():
        hist = verdict_history(s['t'], s['value'], s['std'], inputs=pairs or None, settings=settings.rule_for(name),
                               every=settings.evaluate_every)
        if hist:
            out[name] = (hist[-1][1].status, hist[-1][1].reason)
    return out


def _summary_html(series: Mapping[str, Any], verdicts: Mapping[str, tuple[str, str]]) -> str:
    colors = {'settled': '#2ca02c', 'settling': '#d4a017', 'not-excited': '#9467bd'}
    truth = dict(series.get('truth') or {})
    for name, s in (series.get('parameters_truth') or {}).items():
        if s and len(np.atleast_1d(s.get('value', ()))):
            truth[name] = float(np.atleast_1d(s['value'])[-1])
    rows = []
    for name, s in (series.get('parameters') or {}).items():
        v = np.asarray(s.get('value', ()), dtype=float)
        sd = np.asarray(s.get('std', ()), dtype=float)
        last, last_sd = (float(v[-1]), float(sd[-1])) if v.size else (math.nan, math.nan)
        status, reason = verdicts.get(name, ('-', ''))
        tv = truth.get(name)
        rows.append(f'<tr><td><b>{escape(name)}</b></td><td>{last:.4g}</td><td>&plusmn;{2 * last_sd:.3g}</td>'
                    f'<td>{"-" if tv is None else f"{tv:.4g}"}</td>'
                    f'<td style="color:{colors.get(status, "#000")};font-weight:bold">{escape(status)}</td>'
                    f'<td style="color:#666">{escape(reason)}</td></tr>')
    if not rows:
        return '<div style="font-family:monospace">no parameter estimates</div>'
    return ('<div style="font-family:monospace;font-size:10pt"><div>final values</div>'
            '<table cellpadding="3" style="border-collapse:collapse"><tr style="text-align:left"><th>parameter</th>'
            '<th>value</th><th>2 sigma</th><th>truth</th><th>verdict</th><th>why</th></tr>'
            f'{"".join(rows)}</table></div>')


def write_html(series: Mapping[str, Any], path: str | Path, *, title: str | None = None, max_points: int = 5000,
               settings: MonitorSettings | None = None) -> Path:
    """Write the dashboard's plots of ``series`` (see the module docstring) to ``path`` as one
    self-contained HTML file; returns the path."""
    from bokeh.embed import file_html
    from bokeh.resources import INLINE

    title = title or 'vehicle-estimator report'
    rule_for = (settings or MonitorSettings()).rule_for
    plots = PlotSet(truth=series.get('truth') or {}, title=escape(title), rsd_max=lambda name: rule_for(name).rsd_max)
    for key, cols in series_tables(series).items():
        plots.set(key, decimate(cols, max_points))
    plots.update_truth_lines()
    plots.prune()
    plots.header.text = _summary_html(series, verdicts_of(series, settings))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(file_html(plots.layout, INLINE, title), encoding='utf-8')
    return path
