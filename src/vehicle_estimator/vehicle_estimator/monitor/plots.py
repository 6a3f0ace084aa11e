"""The dashboard's figures (Bokeh), shared by the live server (:mod:`.dashboard`) and the HTML
report (:mod:`.report`): the same plots, filled by streaming or all at once.

Series are addressed by the monitor's buffer keys (``param/b``, ``state/v``, ``truth/v``,
``load/front_left``, ``truth_load/front_left``, ``innov/ay_front``, ``nis``, ``input/steer``,
``input/lateral_accel``). Each gets one ``ColumnDataSource`` named ``series:<key>`` (the browser
test finds them by that name) and its glyphs in the figure of its group:

- parameters: one figure each, estimate with its 2-sigma band, the true value dashed when known;
- states u, v, p, r, roll, sideslip: estimate with 2-sigma band, ground truth;
- tyre loads (one figure per wheel): estimate with 2-sigma band, ground truth;
- innovations: every channel normalised by its standard deviation (innovation / std), with the
  +-2 band; NIS: the joint NIS of each update with its 97.5 % chi-square bound and the dof (the
  expected value);
- inputs: steer and lateral acceleration (the excitation the verdict looks at).
All x axes (measurement time since the first message) are linked.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from .model import STATE_KEYS, WHEELS

PARAM_UNITS = {
    'm': 'kg', 'Ixx': 'kg m^2', 'Izz': 'kg m^2', 'Ixz': 'kg m^2', 'b': 'm', 'c': 'm', 'h': 'm', 'h0': 'm',
    'hf': 'm', 'hr': 'm', 'tf': 'm', 'tr': 'm', 'Kf': 'N m/rad', 'Kr': 'N m/rad', 'Bf': 'N m s/rad',
    'Br': 'N m s/rad', 'C_alpha': 'N/rad', 'K_x': 'N', 'mu': '-', 'B': '-', 'C': '-', 'D': '-', 'E': '-'}
STATE_TITLES = {'u': 'u, longitudinal velocity [m/s]', 'v': 'v, lateral velocity [m/s]',
                'p': 'p, roll rate [rad/s]', 'r': 'r, yaw rate [rad/s]', 'roll': 'roll angle [rad]',
                'sideslip': 'sideslip at the CoG [rad]'}
INPUT_TITLES = {'steer': 'steer, road-wheel angle [deg]', 'lateral_accel': 'lateral acceleration a_y, front [m/s^2]'}
ESTIMATE = '#1f77b4'
TRUTH = '#d62728'
PALETTE = ('#1f77b4', '#ff7f0e', '#2ca02c', '#d62728', '#9467bd', '#8c564b', '#e377c2', '#7f7f7f', '#bcbd22',
           '#17becf')
GROUPS = (('param', 'Parameter estimates (2-sigma band; true value dashed)'),
          ('state', 'States against ground truth (2-sigma band)'),
          ('load', 'Tyre loads Fz [N] against ground truth (2-sigma band)'),
          ('innov', 'Innovations and NIS'),
          ('input', 'Inputs (excitation)'))
KIND_GROUP = {'param': 'param', 'state': 'state', 'truth': 'state', 'load': 'load', 'truth_load': 'load',
              'innov': 'innov', 'nis': 'innov', 'input': 'input'}
#: Group names of the report's series dict -> buffer-key kinds.
SERIES_GROUPS = {'parameters': 'param', 'states': 'state', 'states_truth': 'truth', 'tyre_loads': 'load',
                 'tyre_loads_truth': 'truth_load', 'innovations': 'innov', 'inputs': 'input'}


def _arr(cols: Mapping[str, Any], name: str, n: int) -> np.ndarray:
    if name in cols and cols[name] is not None:
        a = np.asarray(cols[name], dtype=float).ravel()
        if a.size == n:
            return a
        if a.size == 1:
            return np.full(n, float(a[0]))
    return np.full(n, np.nan)


def source_columns(key: str, cols: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """Plotted columns of one series from its raw columns (the monitor's buffer columns)."""
    kind = key.split('/', 1)[0]
    t = np.asarray(cols.get('t', ()), dtype=float).ravel()
    n = t.size
    if kind in ('param', 'state', 'load'):
        v, s = _arr(cols, 'value', n), _arr(cols, 'std', n)
        return {'t': t, 'value': v, 'lo': v - 2 * s, 'hi': v + 2 * s}
    if kind == 'innov':
        inn, s = _arr(cols, 'innovation', n), _arr(cols, 'std', n)
        with np.errstate(divide='ignore', invalid='ignore'):
            z = np.where(s > 0, inn / s, np.nan)
        return {'t': t, 'z': z}
    if kind == 'nis':
        from scipy.stats import chi2
        nis, dof = _arr(cols, 'nis', n), _arr(cols, 'dof', n)
        with np.errstate(invalid='ignore'):
            upper = np.where(dof > 0, chi2.ppf(0.975, np.where(dof > 0, dof, 1)), np.nan)
        return {'t': t, 'nis': nis, 'upper': upper, 'dof': np.where(dof > 0, dof, np.nan)}
    v = _arr(cols, 'value', n)
    if key == 'input/steer':
        v = np.degrees(v)
    return {'t': t, 'value': v}


def decimate(cols: Mapping[str, np.ndarray], max_points: int) -> dict[str, np.ndarray]:
    """Every k-th row so that at most ``max_points`` remain (the last row is always kept)."""
    n = len(cols.get('t', ()))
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
                 title: str = 'vehicle-estimator: parameter convergence') -> None:
        from bokeh.layouts import column
        from bokeh.models import DataRange1d, Div

        self.plot_height = plot_height
        self.columns = columns
        self.truth = {k: float(v) for k, v in (truth or {}).items() if v is not None and math.isfinite(v)}
        self.x_range = DataRange1d(only_visible=True)
        self.sources: dict[str, Any] = {}
        self.truth_sources: dict[str, Any] = {}
        self.figures: dict[str, Any] = {}
        self.header = Div(text='', sizing_mode='stretch_width', name='header')
        self._grids: dict[str, Any] = {}
        self._cells: dict[str, list] = {}
        from bokeh.core.validation import silence
        from bokeh.core.validation.warnings import EMPTY_LAYOUT
        silence(EMPTY_LAYOUT, True)      # groups fill as their first messages arrive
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
        self._innov_count = 0

    # -- figures ------------------------------------------------------------------------------
    def _figure(self, name: str, title: str, group: str, y_label: str = ''):
        from bokeh.layouts import row
        from bokeh.plotting import figure

        fig = self.figures.get(name)
        if fig is not None:
            return fig
        fig = figure(title=title, height=self.plot_height, sizing_mode='stretch_width', x_range=self.x_range,
                     tools='pan,wheel_zoom,box_zoom,reset,save', active_scroll=None, name=f'figure:{name}',
                     x_axis_label='t [s]', y_axis_label=y_label, output_backend='canvas')
        fig.title.text_font_size = '11pt'
        fig.toolbar.logo = None
        self.figures[name] = fig
        cells = self._cells[group]
        cells.append(fig)
        rows = [row(*cells[i:i + self.columns], sizing_mode='stretch_width')
                for i in range(0, len(cells), self.columns)]
        self._grids[group].children = rows
        return fig

    def _band(self, fig, src, color: str, label: str | None = None) -> None:
        fig.varea(x='t', y1='lo', y2='hi', source=src, fill_color=color, fill_alpha=0.2)
        fig.line(x='t', y='value', source=src, line_color=color, line_width=1.5,
                 **({'legend_label': label} if label else {}))

    def ensure(self, key: str):
        """The ColumnDataSource of ``key``, creating it and its glyphs on first use."""
        src = self.sources.get(key)
        if src is not None:
            return src
        from bokeh.models import BoxAnnotation, ColumnDataSource

        kind, _, name = key.partition('/')
        empty = {c: np.empty(0) for c in source_columns(key, {'t': np.empty(0)})}
        src = ColumnDataSource(data=empty, name=f'series:{key}')
        self.sources[key] = src
        if kind == 'param':
            unit = PARAM_UNITS.get(name)
            truth = self.truth.get(name)
            title = name + (f' [{unit}]' if unit else '') + (f'  (true {truth:.4g})' if truth is not None else '')
            fig = self._figure(key, title, 'param')
            self._band(fig, src, ESTIMATE)
            if truth is not None:
                ts = ColumnDataSource(data={'t': np.empty(0), 'value': np.empty(0)}, name=f'truth:{key}')
                self.truth_sources[key] = ts
                fig.line(x='t', y='value', source=ts, line_color=TRUTH, line_dash='dashed', line_width=1.5)
        elif kind in ('state', 'truth'):
            fig = self._figure(f'state/{name}', STATE_TITLES.get(name, name), 'state')
            if kind == 'state':
                self._band(fig, src, ESTIMATE, 'estimate')
            else:
                fig.line(x='t', y='value', source=src, line_color=TRUTH, line_width=1.2, line_alpha=0.8,
                         legend_label='truth')
            self._legend(fig)
        elif kind in ('load', 'truth_load'):
            fig = self._figure(f'load/{name}', f'Fz {name.replace("_", " ")} [N]', 'load')
            if kind == 'load':
                self._band(fig, src, ESTIMATE, 'estimate')
            else:
                fig.line(x='t', y='value', source=src, line_color=TRUTH, line_width=1.2, line_alpha=0.8,
                         legend_label='truth')
            self._legend(fig)
        elif kind == 'innov':
            fig = self.figures.get('innov')
            if fig is None:
                fig = self._figure('innov', 'normalised innovations (innovation / std), +-2 band', 'innov')
                fig.add_layout(BoxAnnotation(bottom=-2, top=2, fill_alpha=0.08, fill_color='green'))
            color = PALETTE[self._innov_count % len(PALETTE)]
            self._innov_count += 1
            fig.line(x='t', y='z', source=src, line_color=color, line_width=1, legend_label=name)
            self._legend(fig)
        elif kind == 'nis':
            fig = self._figure('nis', 'joint NIS per update (97.5 % chi-square bound dashed, dof dotted)', 'innov')
            fig.line(x='t', y='nis', source=src, line_color=ESTIMATE, line_width=1)
            fig.line(x='t', y='upper', source=src, line_color=TRUTH, line_dash='dashed')
            fig.line(x='t', y='dof', source=src, line_color='#2ca02c', line_dash='dotted', line_width=1.5)
        else:
            fig = self._figure(key, INPUT_TITLES.get(name, name), 'input')
            fig.line(x='t', y='value', source=src, line_color='#555555', line_width=1)
        return src

    def prune(self) -> None:
        """Drop the groups that got no figure (for a static report)."""
        keep = [self.layout.children[0], self.header]
        for group, _ in GROUPS:
            if self._cells[group]:
                keep += self._blocks[group]
        self.layout.children = keep

    @staticmethod
    def _legend(fig) -> None:
        if fig.legend:
            fig.legend.location = 'top_left'
            fig.legend.label_text_font_size = '8pt'
            fig.legend.background_fill_alpha = 0.5
            fig.legend.click_policy = 'hide'
            fig.legend.orientation = 'horizontal'

    # -- data -----------------------------------------------------------------------------------
    def set(self, key: str, cols: Mapping[str, Any]) -> None:
        """Replace the data of ``key`` (raw columns)."""
        self.ensure(key).data = source_columns(key, cols)

    def stream(self, key: str, cols: Mapping[str, Any]) -> None:
        """Append rows to ``key`` (raw columns)."""
        data = source_columns(key, cols)
        if len(data['t']):
            self.ensure(key).stream(data)

    def update_truth_lines(self) -> None:
        """Stretch the dashed true-value lines over the time range of their estimate."""
        for key, ts in self.truth_sources.items():
            t = self.sources[key].data['t']
            if len(t):
                t0, t1 = float(t[0]), float(t[-1])
                if list(ts.data['t']) != [t0, t1]:
                    v = self.truth[key.split('/', 1)[1]]
                    ts.data = {'t': np.array([t0, t1]), 'value': np.array([v, v])}


def header_html(snapshot, window: float) -> str:
    """The verdict table and filter status above the plots."""
    from html import escape

    from .terminal import fmt, fmt_signed, status_lines
    colors = {'settled': '#2ca02c', 'settling': '#d4a017', 'not-excited': '#9467bd'}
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
    return (f'<div style="font-family:monospace;font-size:10pt">'
            f'<div>t = {snapshot.t:.2f} s (measurement time)</div>'
            f'<table style="border-collapse:collapse" cellpadding="3"><tr style="text-align:left">'
            f'<th>parameter</th><th>value</th><th>2 sigma</th><th>change {window:g} s</th><th>truth</th>'
            f'<th>verdict</th><th>why</th></tr>{"".join(rows)}</table>{status}</div>')
