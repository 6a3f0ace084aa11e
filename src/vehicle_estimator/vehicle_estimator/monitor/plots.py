"""The dashboard's figures (Bokeh), shared by the live server (:mod:`.dashboard`) and the HTML
report (:mod:`.report`): the same plots, filled by streaming or all at once.

Data come as *tables*: the monitor's per-topic buffers (``param``, ``true_param``, ``state``,
``truth``, ``load``, ``innov``, ``input:steer``, ``input:lateral_accel``; columns in
:mod:`.model`), or, for a report, one table per series with a key ``<kind>:<name>`` (e.g.
``param:b``). Each table is one ``ColumnDataSource`` named ``series:<key>`` (the browser test
finds them by that name), so a live page gets one update per topic. Its series get glyphs in
the figure of their group:

- parameters: two figures each, side by side: the estimate with its 2-sigma band clipped to the
  parameter's bounds (the message's ``lower``/``upper``; an estimate is kept within them, so its
  band is too), the bounds dotted, the true value dashed when known (a constant given by the user,
  or the time series /vehicle/true_parameters of a perturbed run); and its 1-sigma over time on a
  log scale with the settled threshold of the rule (``rsd_max`` times the estimate) dashed;
- states u, v, p, r, roll, sideslip: estimate with 2-sigma band, ground truth;
- tyre loads (one figure per wheel, 2 x 2): estimate with 2-sigma band, ground truth;
- innovations: one figure per sensor channel, normalised by its standard deviation (innovation /
  std) with the +-2 band; NIS: the joint NIS of each update with its 97.5 % chi-square bound and
  the dof (the expected value);
- inputs: steer (in degrees) and lateral acceleration (the excitation the verdict looks at).
Legends sit to the right of the plot area, never over the data.
All x axes (measurement time since the first message) are linked.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

PARAM_UNITS = {
    'm': 'kg', 'Ixx': 'kg m^2', 'Izz': 'kg m^2', 'Ixz': 'kg m^2', 'b': 'm', 'c': 'm', 'h': 'm', 'h0': 'm',
    'hf': 'm', 'hr': 'm', 'tf': 'm', 'tr': 'm', 'Kf': 'N m/rad', 'Kr': 'N m/rad', 'Bf': 'N m s/rad',
    'Br': 'N m s/rad', 'C_alpha': 'N/rad', 'K_x': 'N', 'mu': '-', 'B': '-', 'C': '-', 'D': '-', 'E': '-'}
STATE_TITLES = {'u': 'u, longitudinal velocity [m/s]', 'v': 'v, lateral velocity [m/s]',
                'p': 'p, roll rate [rad/s]', 'r': 'r, yaw rate [rad/s]', 'roll': 'roll angle [rad]',
                'sideslip': 'sideslip at the configured sideslip_point [rad]'}
INPUT_TITLES = {'steer': 'steer, road-wheel angle [deg]', 'lateral_accel': 'lateral acceleration a_y, front [m/s^2]'}
ESTIMATE = '#1f77b4'
TRUTH = '#d62728'
PALETTE = ('#1f77b4', '#ff7f0e', '#2ca02c', '#d62728', '#9467bd', '#8c564b', '#e377c2', '#7f7f7f', '#bcbd22',
           '#17becf')
BOUND = '#555555'
GROUPS = (('param', 'Parameter estimates (2-sigma band clipped to the bounds; bounds dotted; true value dashed) '
                    'and their 1-sigma (log scale; settled threshold dashed)'),
          ('state', 'States against ground truth (2-sigma band)'),
          ('load', 'Tyre loads Fz [N] against ground truth (2-sigma band)'),
          ('innov', 'Innovations per sensor (innovation / std, +-2 band) and NIS'),
          ('input', 'Inputs (excitation)'))
#: Plots per row of each group (at most ``columns``): the four wheels as a 2 x 2 grid.
GROUP_COLUMNS = {'param': 2, 'load': 2, 'innov': 3, 'input': 2}
#: The rule's default relative standard deviation for "settled" (see :mod:`.rules`)
DEFAULT_RSD_MAX = 0.15


def _arr(cols: Mapping[str, Any], name: str, n: int) -> np.ndarray:
    a = np.asarray(cols[name], dtype=float).ravel()
    if a.size == n:
        return a
    if a.size == 1:
        return np.full(n, float(a[0]))
    raise ValueError(f'column {name!r} has {a.size} values for {n} times')


def source_columns(key: str, cols: Mapping[str, Any],
                   rsd_max: Callable[[str], float] | None = None) -> dict[str, np.ndarray]:
    """Plotted columns of a table from its raw columns: ``value:X`` with ``std:X`` gives
    ``value:X``, ``lo:X``, ``hi:X`` (2 sigma), clipped to ``lower:X`` / ``upper:X`` when the table
    has them (bounds pass through, +-inf as NaN); a parameter table (``param``) also keeps
    ``std:X`` and gets ``rsdlim:X`` = ``rsd_max(X) * |value|`` (the settled threshold of the
    1-sigma); ``inn:S`` with ``std:S`` gives ``z:S`` (normalised innovation); ``nis`` and ``dof``
    give ``nis``, ``upper`` (97.5 % chi-square bound), ``dof``; ``input:steer`` is converted to
    degrees; other columns pass through."""
    t = np.asarray(cols.get('t', ()), dtype=float).ravel()
    n = t.size
    out = {'t': t}
    param = key.split(':', 1)[0] == 'param'
    for c in cols:
        if c == 't' or c.startswith(('lower:', 'upper:')):
            continue
        if c.startswith('std:'):
            if param:
                name = c[4:]
                out[c] = _arr(cols, c, n)
                if f'value:{name}' in cols:
                    limit = rsd_max(name) if rsd_max is not None else DEFAULT_RSD_MAX
                    out[f'rsdlim:{name}'] = limit * np.abs(_arr(cols, f'value:{name}', n))
            continue
        if c.startswith('value:'):
            name = c[6:]
            v = _arr(cols, c, n)
            if key.startswith('input:steer'):
                v = np.degrees(v)
            out[c] = v
            if f'std:{name}' in cols:
                s = _arr(cols, f'std:{name}', n)
                lo, hi = v - 2 * s, v + 2 * s
                for b in ('lower', 'upper'):
                    if f'{b}:{name}' in cols:
                        bound = _arr(cols, f'{b}:{name}', n)
                        bound = np.where(np.isfinite(bound), bound, np.nan)
                        out[f'{b}:{name}'] = bound
                        # fmax / fmin: a NaN bound (unbounded) leaves the band as it is
                        lo, hi = (np.fmax(lo, bound), hi) if b == 'lower' else (lo, np.fmin(hi, bound))
                out[f'lo:{name}'] = lo
                out[f'hi:{name}'] = hi
        elif c.startswith('inn:'):
            name = c[4:]
            inn = _arr(cols, c, n)
            s = _arr(cols, f'std:{name}', n) if f'std:{name}' in cols else np.full(n, np.nan)
            with np.errstate(divide='ignore', invalid='ignore'):
                out[f'z:{name}'] = np.where(s > 0, inn / s, np.nan)
        elif c == 'dof':
            from scipy.stats import chi2
            dof = _arr(cols, c, n)
            ok = dof > 0
            out['dof'] = np.where(ok, dof, np.nan)
            out['upper'] = np.where(ok, chi2.ppf(0.975, np.where(ok, dof, 1.0)), np.nan)
        else:
            out[c] = _arr(cols, c, n)
    return out


def decimate(cols: Mapping[str, Any], max_points: int) -> dict[str, Any]:
    """Every k-th row so that at most ``max_points`` remain (the last row is always kept)."""
    n = len(np.atleast_1d(cols.get('t', ())))
    if n <= max_points:
        return dict(cols)
    idx = np.unique(np.r_[np.arange(0, n, int(math.ceil(n / max_points))), n - 1])
    out = {}
    for k, v in cols.items():
        a = np.asarray(v)
        out[k] = a[idx] if a.ndim == 1 and a.size == n else a     # scalars (e.g. a constant dof) as they are
    return out


class PlotSet:
    """The figures of one document (a browser session or a report)."""

    def __init__(self, *, plot_height: int = 190, columns: int = 3, truth: Mapping[str, float] | None = None,
                 title: str = 'vehicle-estimator: parameter convergence',
                 rsd_max: Callable[[str], float] | None = None) -> None:
        """``rsd_max(name)``: the rule's settled threshold of sigma / |estimate| for a parameter
        (``MonitorSettings.rule_for(name).rsd_max``; default 15 %)."""
        from bokeh.core.validation import silence
        from bokeh.core.validation.warnings import EMPTY_LAYOUT
        from bokeh.layouts import column
        from bokeh.models import DataRange1d, Div

        silence(EMPTY_LAYOUT, True)      # groups fill as their first messages arrive
        self.plot_height = plot_height
        self.columns = columns
        self.rsd_max = rsd_max or (lambda name: DEFAULT_RSD_MAX)
        self.truth = {k: float(v) for k, v in (truth or {}).items() if v is not None and math.isfinite(v)}
        self.x_range = DataRange1d(only_visible=True)
        self.sources: dict[str, Any] = {}
        self.truth_sources: dict[str, Any] = {}
        self.figures: dict[str, Any] = {}
        self._glyphs: set[tuple[str, str]] = set()
        self.header = Div(text='', sizing_mode='stretch_width', name='header')
        self._grids: dict[str, Any] = {}
        self._cells: dict[str, list] = {}
        self._blocks: dict[str, tuple] = {}
        blocks = [Div(text=f'<h2 style="margin:4px 0">{title}</h2>', sizing_mode='stretch_width'), self.header]
        for group, heading in GROUPS:
            grid = column(sizing_mode='stretch_width', name=f'group:{group}')
            self._grids[group] = grid
            self._cells[group] = []
            block = (Div(text=f'<h3 style="margin:8px 0 0 0">{heading}</h3>', sizing_mode='stretch_width'), grid)
            self._blocks[group] = block
            blocks += block
        self.layout = column(*blocks, sizing_mode='stretch_width', name='dashboard')

    # -- figures ------------------------------------------------------------------------------
    def _figure(self, name: str, title: str, group: str, *, legend: bool = False, log: bool = False):
        """The figure ``name`` (made on first use); ``legend``: with a legend to the right of the
        plot area (glyphs with ``legend_label`` go into it); ``log``: log-scale y axis."""
        from bokeh.layouts import row
        from bokeh.models import Legend
        from bokeh.plotting import figure

        fig = self.figures.get(name)
        if fig is not None:
            return fig
        fig = figure(title=title, height=self.plot_height, sizing_mode='stretch_width', x_range=self.x_range,
                     tools='pan,wheel_zoom,box_zoom,reset,save', active_scroll=None, name=f'figure:{name}',
                     x_axis_label='t [s]', output_backend='canvas', y_axis_type='log' if log else 'linear')
        fig.title.text_font_size = '11pt'
        fig.toolbar.logo = None
        if legend:
            fig.add_layout(Legend(location='top_left', label_text_font_size='8pt', click_policy='hide',
                                  spacing=0, padding=4, margin=4, glyph_width=16, glyph_height=12), 'right')
        self.figures[name] = fig
        cells = self._cells[group]
        cells.append(fig)
        ncol = min(self.columns, GROUP_COLUMNS.get(group, self.columns))
        self._grids[group].children = [row(*cells[i:i + ncol], sizing_mode='stretch_width')
                                       for i in range(0, len(cells), ncol)]
        return fig

    def _param_figure(self, name: str):
        key = f'param/{name}'
        if key in self.figures:
            return self.figures[key]
        from bokeh.models import ColumnDataSource
        unit = PARAM_UNITS.get(name)
        truth = self.truth.get(name)
        title = name + (f' [{unit}]' if unit else '') + (f'  (true {truth:.4g})' if truth is not None else '')
        fig = self._figure(key, title, 'param', legend=True)
        self._figure(f'sigma/{name}', f'1-sigma of {name}' + (f' [{unit}]' if unit else '') + ', log scale',
                     'param', legend=True, log=True)
        if truth is not None:
            ts = ColumnDataSource(data={'t': np.empty(0), 'value': np.empty(0)}, name=f'truth:{key}')
            self.truth_sources[name] = ts
            fig.line(x='t', y='value', source=ts, line_color=TRUTH, line_dash='dashed', line_width=1.5,
                     level='overlay', legend_label='truth')
        return fig

    @staticmethod
    def _band(fig, src, name: str, color: str, label: str | None = None) -> None:
        fig.varea(x='t', y1=f'lo:{name}', y2=f'hi:{name}', source=src, fill_color=color, fill_alpha=0.2)
        fig.line(x='t', y=f'value:{name}', source=src, line_color=color, line_width=1.5,
                 **({'legend_label': label} if label else {}))

    @staticmethod
    def _truth_line(fig, src, column: str) -> None:
        # on top of the estimate and its band, whichever topic came first
        fig.line(x='t', y=column, source=src, line_color=TRUTH, line_width=1.2, line_alpha=0.8, legend_label='truth',
                 level='overlay')

    def _glyphs_for(self, key: str, src, columns) -> None:
        """Glyphs for the series of table ``key`` that have none yet."""
        from bokeh.models import BoxAnnotation

        kind = key.split(':', 1)[0]
        columns = list(columns)
        if 'nis' in columns:                  # the NIS figure after the sensors' innovation figures
            columns = [c for c in columns if c != 'nis'] + ['nis']
        for c in columns:
            if (key, c) in self._glyphs or c == 't':
                continue
            prefix, _, name = c.partition(':')
            if kind == 'param' and prefix == 'value':
                self._band(self._param_figure(name), src, name, ESTIMATE, 'estimate')
            elif kind == 'param' and prefix in ('lower', 'upper'):
                self._param_figure(name).line(x='t', y=c, source=src, line_color=BOUND, line_dash='dotted',
                                              line_width=1.5, legend_label='bounds', name=f'bound:{name}:{prefix}')
            elif kind == 'param' and prefix == 'std':
                self._param_figure(name)
                fig = self.figures[f'sigma/{name}']
                fig.line(x='t', y=c, source=src, line_color=ESTIMATE, line_width=1.5, legend_label='1-sigma',
                         name=f'sigma:{name}')
            elif kind == 'param' and prefix == 'rsdlim':
                self._param_figure(name)
                fig = self.figures[f'sigma/{name}']
                fig.line(x='t', y=c, source=src, line_color=TRUTH, line_dash='dashed', line_width=1.2,
                         legend_label=f'settled below: {100 * self.rsd_max(name):g} % of |estimate|')
            elif kind == 'true_param' and prefix == 'value':
                self._param_figure(name).line(x='t', y=c, source=src, line_color=TRUTH, line_dash='dashed',
                                              line_width=1.5, level='overlay', legend_label='truth')
            elif kind == 'state' and prefix == 'value':
                fig = self._figure(f'state/{name}', STATE_TITLES.get(name, name), 'state', legend=True)
                self._band(fig, src, name, ESTIMATE, 'estimate')
            elif kind == 'truth' and prefix == 'value':
                fig = self._figure(f'state/{name}', STATE_TITLES.get(name, name), 'state', legend=True)
                self._truth_line(fig, src, c)
            elif kind in ('load', 'truth') and prefix in ('value', 'fz'):
                fig = self._figure(f'load/{name}', f'Fz {name.replace("_", " ")} [N]', 'load', legend=True)
                if kind == 'load':
                    self._band(fig, src, name, ESTIMATE, 'estimate')
                else:
                    self._truth_line(fig, src, c)
            elif kind == 'innov' and prefix == 'z':
                fig = self._figure(f'innov/{name}', f'{name}: innovation / std (+-2 band)', 'innov')
                if not fig.center or not any(isinstance(a, BoxAnnotation) for a in fig.center):
                    fig.add_layout(BoxAnnotation(bottom=-2, top=2, fill_alpha=0.08, fill_color='green'))
                fig.line(x='t', y=c, source=src, line_color=ESTIMATE, line_width=1, name=f'innovation:{name}')
            elif kind == 'innov' and c == 'nis':
                fig = self._figure('nis', 'joint NIS (97.5 % chi-square bound dashed, dof dotted)', 'innov')
                fig.line(x='t', y='nis', source=src, line_color=ESTIMATE, line_width=1)
                fig.line(x='t', y='upper', source=src, line_color=TRUTH, line_dash='dashed', level='overlay')
                fig.line(x='t', y='dof', source=src, line_color='#2ca02c', line_dash='dotted', line_width=2,
                         level='overlay')
            elif kind == 'input' and prefix == 'value':
                fig = self._figure(f'input/{name}', INPUT_TITLES.get(name, name), 'input')
                fig.line(x='t', y=c, source=src, line_color='#555555', line_width=1)
            self._glyphs.add((key, c))

    def prune(self) -> None:
        """Drop the groups that got no figure (for a static report)."""
        keep = [self.layout.children[0], self.header]
        for group, _ in GROUPS:
            if self._cells[group]:
                keep += self._blocks[group]
        self.layout.children = keep

    # -- data -----------------------------------------------------------------------------------
    def _columns(self, key: str, cols: Mapping[str, Any]) -> dict[str, np.ndarray]:
        return source_columns(key, cols, self.rsd_max)

    def _source(self, key: str, data: dict[str, np.ndarray]):
        from bokeh.models import ColumnDataSource
        src = self.sources.get(key)
        if src is None:
            src = self.sources[key] = ColumnDataSource(data=data, name=f'series:{key}')
        return src

    def set(self, key: str, cols: Mapping[str, Any]) -> None:
        """Replace the data of table ``key`` (raw columns)."""
        data = self._columns(key, cols)
        src = self.sources.get(key)
        if src is not None:
            n = len(data['t'])
            for c in src.data:                 # columns a previous name set had: keep them, empty
                data.setdefault(c, np.full(n, np.nan))
            src.data = data
        else:
            src = self._source(key, data)
        self._glyphs_for(key, src, data)

    def stream(self, key: str, cols: Mapping[str, Any]) -> None:
        """Append rows to table ``key`` (raw columns; the same columns as at its last ``set``)."""
        data = self._columns(key, cols)
        n = len(data['t'])
        if not n:
            return
        src = self.sources.get(key)
        if src is None:
            self.set(key, cols)
            return
        for c in src.data:
            data.setdefault(c, np.full(n, np.nan))
        src.stream(data)

    def update_truth_lines(self) -> None:
        """Stretch the dashed constant true-value lines over the time range of the estimates."""
        t_range = None
        for key, src in self.sources.items():
            if key.split(':', 1)[0] == 'param' and len(src.data['t']):
                t = src.data['t']
                lo, hi = float(t[0]), float(t[-1])
                t_range = (lo, hi) if t_range is None else (min(t_range[0], lo), max(t_range[1], hi))
        if t_range is None:
            return
        for name, ts in self.truth_sources.items():
            if list(ts.data['t']) != list(t_range):
                v = self.truth[name]
                ts.data = {'t': np.array(t_range), 'value': np.array([v, v])}


def header_html(snapshot, window: float) -> str:
    """The verdict table and filter status above the plots."""
    from html import escape

    from .terminal import fmt, fmt_signed, run_state_text, status_lines
    colors = {'settled': '#2ca02c', 'settling': '#d4a017', 'not-excited': '#9467bd'}
    state_colors = {'running': '#2ca02c', 'ended': '#555555', 'waiting': '#d4a017'}
    rows = []
    for r in snapshot.parameters:
        v = r.verdict
        was = f' (was {r.last_excited})' if v.status == 'not-excited' and r.last_excited else ''
        rows.append(
            f'<tr><td><b>{escape(r.name)}</b></td><td style="text-align:right">{fmt(r.value)}</td>'
            f'<td style="text-align:right">&plusmn;{fmt(2 * r.std, 3)}</td>'
            f'<td style="text-align:right">{fmt_signed(r.change)}</td><td style="text-align:right">{fmt(r.truth)}</td>'
            f'<td class="verdict" data-param="{escape(r.name)}" style="color:{colors.get(v.status, "#000")};'
            f'font-weight:bold">{escape(v.status)}{escape(was)}</td>'
            f'<td style="color:#666">{escape(v.reason)}</td></tr>')
    if not rows:
        rows.append('<tr><td colspan="7" style="color:#666">waiting for /estimator/parameters ...</td></tr>')
    status = ''.join(f'<div>{escape(line)}</div>' for line in status_lines(snapshot, window))
    state = snapshot.state
    return (f'<div style="font-family:monospace;font-size:10pt">'
            f'<div class="run-state" data-state="{state}" style="font-weight:bold;color:{state_colors[state]}">'
            f'{escape(run_state_text(snapshot))}</div>'
            f'<div>t = {snapshot.t:.2f} s (measurement time)</div>'
            f'<table style="border-collapse:collapse" cellpadding="3"><tr style="text-align:left">'
            f'<th>parameter</th><th>value</th><th>2 sigma</th><th>change {window:g} s</th><th>truth</th>'
            f'<th>verdict</th><th>why</th></tr>{"".join(rows)}</table>{status}</div>')


#: Report series groups -> (table kind, raw column names of one series named n).
SERIES_TABLES = {
    'parameters': ('param', lambda n: {'value': f'value:{n}', 'std': f'std:{n}', 'lower': f'lower:{n}',
                                       'upper': f'upper:{n}'}),
    'parameters_truth': ('true_param', lambda n: {'value': f'value:{n}'}),
    'states': ('state', lambda n: {'value': f'value:{n}', 'std': f'std:{n}'}),
    'states_truth': ('truth', lambda n: {'value': f'value:{n}'}),
    'tyre_loads': ('load', lambda n: {'value': f'value:{n}', 'std': f'std:{n}'}),
    'tyre_loads_truth': ('truth', lambda n: {'value': f'fz:{n}'}),
    'innovations': ('innov', lambda n: {'innovation': f'inn:{n}', 'std': f'std:{n}'}),
    'inputs': ('input', lambda n: {'value': f'value:{n}'}),
}


def series_tables(series: Mapping[str, Any]) -> dict[str, dict[str, np.ndarray]]:
    """The report's per-series dicts as tables ``<kind>:<group>/<name>`` (one series each)."""
    tables: dict[str, dict[str, np.ndarray]] = {}
    for group, (kind, names) in SERIES_TABLES.items():
        for name, s in (series.get(group) or {}).items():
            if not s or len(np.atleast_1d(s.get('t', ()))) == 0:
                continue
            cols = {'t': np.asarray(s['t'], dtype=float)}
            for field, col in names(name).items():
                if field in s and s[field] is not None:
                    cols[col] = np.asarray(s[field], dtype=float)
            key = f'{kind}:{name}' if group != 'tyre_loads_truth' else f'{kind}:fz_{name}'
            if kind == 'input':
                key = f'input:{name}'
            tables[key] = cols
    nis = series.get('nis')
    if nis and len(np.atleast_1d(nis.get('t', ()))):
        tables['innov:nis'] = {'t': np.asarray(nis['t'], dtype=float), 'nis': np.asarray(nis['nis'], dtype=float),
                               'dof': np.asarray(nis.get('dof', np.nan), dtype=float)}
    return tables
