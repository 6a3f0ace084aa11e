"""Settings of the monitor and the dashboard: ``config/monitor.yaml`` (validated; every error
names the bad key and the valid ones)."""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from ..yamlio import as_finite, brief, label, read_yaml
from .rules import RuleSettings

RULE_KEYS = tuple(f.name for f in fields(RuleSettings))
TOP_KEYS = ('rule', 'parameters', 'evaluate_every', 'nis_window', 'nis_probability', 'topic_timeout',
            'history_points', 'dashboard', 'truth')
DASHBOARD_KEYS = ('host', 'port', 'update_period', 'plot_height', 'columns')
#: upper bounds of the integer settings
MAX_HISTORY_POINTS, MAX_PLOT_HEIGHT, MAX_COLUMNS = 1_000_000, 10_000, 24


class MonitorConfigError(ValueError):
    pass


@dataclass(frozen=True)
class DashboardSettings:
    host: str = '127.0.0.1'      # bound to loopback unless asked otherwise
    port: int = 5006
    update_period: float = 0.5   # s between pushes of new points to each open page
    plot_height: int = 190       # px
    columns: int = 3             # plots per row


@dataclass(frozen=True)
class MonitorSettings:
    rule: RuleSettings = field(default_factory=RuleSettings)
    parameters: dict[str, dict[str, Any]] = field(default_factory=dict)   # per-parameter rule overrides
    evaluate_every: float = 0.5      # s of measurement time between verdict evaluations
    nis_window: float = 10.0         # s of measurement time for the mean NIS and its chi-square band
    nis_probability: float = 0.95    # two-sided probability of the band
    topic_timeout: float = 1.0       # s of wall time without messages before a topic counts as silent
    history_points: int = 2000       # points kept per plotted series (progressive decimation beyond)
    dashboard: DashboardSettings = field(default_factory=DashboardSettings)
    truth: dict[str, float] = field(default_factory=dict)  # true parameter values, when known

    def rule_for(self, name: str) -> RuleSettings:
        from .rules import settings_for
        return settings_for(name, self.rule, self.parameters)


def _number(value: Any, where: str, *, positive: bool = True, integer: bool = False,
            upper: float | None = None) -> float:
    x = as_finite(value)
    if not math.isfinite(x):
        raise MonitorConfigError(f'{where}: expected a number, got {brief(value)}')
    if integer and int(x) != x:
        raise MonitorConfigError(f'{where}: expected an integer, got {brief(value)}')
    if positive and x <= 0:
        raise MonitorConfigError(f'{where}: must be > 0, got {brief(value)}')
    if upper is not None and x > upper:
        raise MonitorConfigError(f'{where}: must be <= {upper:g}, got {brief(value)}')
    return int(x) if integer else x


def _check_keys(data: Mapping[str, Any], valid: tuple[str, ...], where: str) -> None:
    bad = [k for k in data if k not in valid]
    if bad:
        shown = ', '.join(brief(k, 60) for k in bad[:10]) + (f' and {len(bad) - 10} more' if len(bad) > 10 else '')
        raise MonitorConfigError(f'{where}: unknown key(s) {shown}; valid keys: {", ".join(valid)}')


def _rule(data: Mapping[str, Any], base: RuleSettings, where: str) -> RuleSettings:
    if not isinstance(data, Mapping):
        raise MonitorConfigError(f'{where}: expected a mapping of {", ".join(RULE_KEYS)}')
    _check_keys(data, RULE_KEYS, where)
    values = {f.name: getattr(base, f.name) for f in fields(RuleSettings)}
    for k, v in data.items():              # what RuleSettings takes: short names, finite numbers
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            _number(v, f'{where}.{k}', positive=False)
        elif not (v is None or isinstance(v, bool) or (isinstance(v, str) and len(v) <= 100)):
            raise MonitorConfigError(f'{where}.{k}: expected a number or a name, got {brief(v)}')
    values.update(data)
    try:
        return RuleSettings(**values)
    except (TypeError, ValueError) as exc:
        raise MonitorConfigError(f'{where}: {exc}') from None


def from_dict(data: Mapping[str, Any] | None, source: str = '<dict>') -> MonitorSettings:
    data = dict(data or {})
    _check_keys(data, TOP_KEYS, source)
    rule = _rule(data.get('rule') or {}, RuleSettings(), f'{source}: rule')
    params: dict[str, dict[str, Any]] = {}
    if not isinstance(data.get('parameters') or {}, Mapping):
        raise MonitorConfigError(f'{source}: parameters: expected a mapping of parameter name to rule settings')
    for name, over in (data.get('parameters') or {}).items():
        _rule(over or {}, rule, f'{source}: parameters.{label(name)}')   # validates
        params[str(name)] = dict(over or {})
    dash = data.get('dashboard') or {}
    if not isinstance(dash, Mapping):
        raise MonitorConfigError(f'{source}: dashboard: expected a mapping of {", ".join(DASHBOARD_KEYS)}')
    _check_keys(dash, DASHBOARD_KEYS, f'{source}: dashboard')
    d = DashboardSettings()
    dashboard = DashboardSettings(
        host=_host(dash.get('host', d.host), f'{source}: dashboard.host'),
        port=_number(dash.get('port', d.port), f'{source}: dashboard.port', positive=False, integer=True),
        update_period=_number(dash.get('update_period', d.update_period), f'{source}: dashboard.update_period'),
        plot_height=_number(dash.get('plot_height', d.plot_height), f'{source}: dashboard.plot_height', integer=True,
                            upper=MAX_PLOT_HEIGHT),
        columns=_number(dash.get('columns', d.columns), f'{source}: dashboard.columns', integer=True,
                        upper=MAX_COLUMNS))
    if not 0 <= dashboard.port <= 65535:
        raise MonitorConfigError(f'{source}: dashboard.port must be 0..65535, got {dashboard.port}')
    if not isinstance(data.get('truth') or {}, Mapping):
        raise MonitorConfigError(f'{source}: truth: expected a mapping of parameter name to value')
    truth = {str(k): _number(v, f'{source}: truth.{label(k)}', positive=False)
             for k, v in (data.get('truth') or {}).items()}
    m = MonitorSettings()
    prob = _number(data.get('nis_probability', m.nis_probability), f'{source}: nis_probability')
    if not prob < 1:
        raise MonitorConfigError(f'{source}: nis_probability must be in (0, 1), got {prob}')
    points = _number(data.get('history_points', m.history_points), f'{source}: history_points', integer=True,
                     upper=MAX_HISTORY_POINTS)
    if points < 16:
        raise MonitorConfigError(f'{source}: history_points must be >= 16, got {points}')
    return MonitorSettings(
        rule=rule, parameters=params,
        evaluate_every=_number(data.get('evaluate_every', m.evaluate_every), f'{source}: evaluate_every'),
        nis_window=_number(data.get('nis_window', m.nis_window), f'{source}: nis_window'),
        nis_probability=prob,
        topic_timeout=_number(data.get('topic_timeout', m.topic_timeout), f'{source}: topic_timeout'),
        history_points=points, dashboard=dashboard, truth=truth)


def load(path: str | Path | None) -> MonitorSettings:
    """Settings from a YAML file (None: the defaults)."""
    if path is None:
        return MonitorSettings()
    path = Path(path)
    data = read_yaml(path, 'monitor settings file', MonitorConfigError) or {}
    if not isinstance(data, Mapping):
        raise MonitorConfigError(f'{path}: top level must be a mapping with keys {", ".join(TOP_KEYS)}')
    return from_dict(data, str(path))


def _host(value: Any, where: str) -> str:
    if not isinstance(value, str) or not 0 < len(value) <= 253:
        raise MonitorConfigError(f'{where}: expected a host name or address, got {brief(value)}')
    return value


def default_config_path() -> Path | None:
    """``config/monitor.yaml`` of the source tree when the package runs from it, else of the
    installed package's share folder (colcon); None where neither has one."""
    from ..config import resolve_path
    path = resolve_path('config/monitor.yaml')
    return path.resolve() if path.is_file() else None
