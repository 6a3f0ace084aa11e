"""The overview of a fleet run: ``report.png`` (the adapted parameters of each vehicle over its
logs with their 2-sigma bars; the mean NIS of each log against its 95 % band, worst logs first)
and ``report.html`` (the figure and the table of logs, worst first: failed, damaged, degraded,
then by how far the mean NIS lies outside its band)."""
from __future__ import annotations

import html
import math
import os
from pathlib import Path
from typing import Any

from .dataset import VERDICTS
from .run import parameter_rows

PNG, HTML = 'report.png', 'report.html'
MAX_BARS = 60          # logs drawn in the NIS panel (the worst ones)
COLOURS = {'failed': 'tab:red', 'damaged': 'tab:orange', 'degraded': 'tab:olive', 'ok': 'tab:green'}


def nis_excess(r: dict[str, Any]) -> float:
    """How far (log ratio) the log's mean NIS lies outside its 95 % band; 0 inside, inf without one."""
    m, lo, hi = r.get('mean_nis'), r.get('nis_band_low'), r.get('nis_band_high')
    if m is None or lo is None or hi is None or not m > 0:
        return math.inf
    return max(math.log(m / hi), math.log(lo / m), 0.0)


def worst_first(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return sorted(rows, key=lambda r: (VERDICTS.index(r['verdict']), -nis_excess(r), -(r.get('n_warnings') or 0),
                                       r['vehicle'], r['log']))


def write_report(out: Path, rows: list[dict[str, Any]]) -> dict[str, Path]:
    ordered = worst_first(rows)
    png = _figure(out / PNG, rows, ordered)
    tmp = out / (HTML + '.tmp')
    tmp.write_text(_html(ordered))
    os.replace(tmp, out / HTML)
    return {'png': png, 'html': out / HTML}


def _figure(path: Path, rows: list[dict[str, Any]], ordered: list[dict[str, Any]]) -> Path:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    hist = parameter_rows(rows)
    names = sorted({h['parameter'] for h in hist})
    fig, axes = plt.subplots(2, max(len(names), 1), figsize=(5 * max(len(names), 1) + 2, 8), squeeze=False)
    for ax, name in zip(axes[0], names):
        for vehicle in sorted({h['vehicle'] for h in hist}):
            pts = [h for h in hist if h['vehicle'] == vehicle and h['parameter'] == name]
            ax.errorbar(range(len(pts)), [h['value'] for h in pts], yerr=[2 * (h['std'] or 0.0) for h in pts],
                        marker='o', capsize=3, label=vehicle)
        ax.set(title=f'{name} at the end of each log (2 sigma)', xlabel='log of the vehicle, by start time')
        ax.legend(fontsize='small')
    nis = fig.add_subplot(2, 1, 2)
    for ax in axes[1]:
        ax.remove()
    shown = ordered[:MAX_BARS]
    for i, r in enumerate(shown):
        m = r.get('mean_nis')
        colour = COLOURS[r['verdict']]
        if m is None:
            nis.plot(i, 0, 'x', color=colour, markersize=10)
            continue
        nis.bar(i, m, color=colour)
        nis.plot([i - 0.4, i + 0.4], [r['nis_band_low']] * 2, 'k-', [i - 0.4, i + 0.4], [r['nis_band_high']] * 2, 'k-')
    nis.set_xticks(range(len(shown)), [f'{r["vehicle"]}/{r["log"]}' for r in shown], rotation=90, fontsize='small')
    nis.set(title='mean NIS per log against its 95 % band (black), worst first; x: no output',
            ylabel='mean NIS')
    fig.tight_layout()
    tmp = path.with_suffix('.tmp.png')
    fig.savefig(tmp, dpi=80)
    plt.close(fig)
    os.replace(tmp, path)
    return path


def _html(ordered: list[dict[str, Any]]) -> str:
    counts = {v: sum(r['verdict'] == v for r in ordered) for v in VERDICTS}
    head = ('vehicle', 'log', 'verdict', 'error or first warning', 'duration s', 'steps', 'mean NIS',
            '95 % band', 'final parameters (sigma)')
    lines = ['<!DOCTYPE html><html><head><meta charset="utf-8"><title>fleet replay</title>',
             '<style>td,th{padding:2px 8px;border-bottom:1px solid #ddd;text-align:left}</style></head><body>',
             f'<h1>fleet replay: {len(ordered)} logs</h1><p>' + ', '.join(f'{n} {v}' for v, n in counts.items()) + '</p>',
             f'<img src="{PNG}" alt="parameters and NIS per log">', '<table><tr>'
             + ''.join(f'<th>{h}</th>' for h in head) + '</tr>']
    for r in ordered:
        why = r.get('error') or (r.get('warnings') or [''])[0]
        band = '' if r.get('nis_band_low') is None else f'{r["nis_band_low"]:.3g} .. {r["nis_band_high"]:.3g}'
        params = ', '.join(f'{p} {v:.4g} ({(r.get("parameters_std") or {}).get(p) or 0:.2g})'
                           for p, v in (r.get('parameters') or {}).items())
        cells = (r['vehicle'], r['log'], r['verdict'], why, _num(r.get('duration_s')), _num(r.get('steps')),
                 _num(r.get('mean_nis')), band, params)
        lines.append('<tr>' + ''.join(f'<td>{html.escape(str(c))}</td>' for c in cells) + '</tr>')
    return '\n'.join([*lines, '</table></body></html>', ''])


def _num(v: Any) -> str:
    return '' if v is None else f'{v:.4g}' if isinstance(v, float) else str(v)
