"""Live monitoring of parameter convergence: terminal view, browser dashboard, HTML report.

- :mod:`.rules` - the settled / settling / not-excited verdict (ROS-free, documented there);
- :mod:`.model` - :class:`Monitor`, fed with the topic contract's plain-dict messages;
- :mod:`.terminal` - rich live table, plain lines when not on a TTY;
- :mod:`.dashboard` - Bokeh server (127.0.0.1 by default), :mod:`.plots` its figures;
- :mod:`.report` - the same plots as one self-contained HTML file (``write_html``);
- :mod:`.foxglove` - opt-in Foxglove live server on loopback (``--foxglove PORT``; foxglove-sdk);
- :mod:`.ros` - the thin rclpy layer; :mod:`.cli` - console scripts ``monitor`` and ``dashboard``.

Importing this package imports neither rclpy, nor bokeh, nor rich, nor foxglove.
"""
from .model import Monitor, series_from_messages
from .rules import NOT_EXCITED, SETTLED, SETTLING, RuleSettings, Verdict, judge, verdict_history
from .settings import MonitorSettings, load as load_settings

__all__ = ['Monitor', 'series_from_messages', 'RuleSettings', 'Verdict', 'judge', 'verdict_history',
           'MonitorSettings', 'load_settings', 'SETTLED', 'SETTLING', 'NOT_EXCITED']
